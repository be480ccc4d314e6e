"""What a run says while it goes (``trainers/progress.py``): the budget line, the compile said once
per compile, and one estimate whose rate leaves the compile's seconds out."""

from __future__ import annotations

import re
import time

from omegaconf import OmegaConf

from torchrl_impper.trainers import progress as progress_module
from torchrl_impper.trainers.fused_step import CompileClock, CompileClocks
from torchrl_impper.trainers.progress import Progress, budget_line, duration


def test_durations_read_in_the_largest_unit_that_fits_twice():
    seconds = (42, 119, 390, 3.2 * 3600, 1.4 * 86_400, 2.5 * 86_400)
    assert [duration(s) for s in seconds] == ["42 s", "119 s", "6.5 min", "3.2 h", "33.6 h", "2.5 days"]


def test_the_budget_line_names_the_keys_that_set_it():
    cfg = OmegaConf.create({"collector": {"total_frames": 60_000}, "eval": {"stop_return": 475.0}})
    assert budget_line(cfg, 0) == (
        "budget: 60,000 frames (collector.total_frames); stops early at a greedy return >= 475.0 "
        "(eval.stop_return)"
    )
    cfg.eval.stop_return = None
    assert budget_line(cfg, 3_040) == "budget: 60,000 frames (collector.total_frames), from 3,040 (resumed)"


def test_the_estimate_leaves_the_compile_out_and_each_is_said_once(monkeypatch):
    monkeypatch.setattr(progress_module, "ESTIMATE_AFTER", (2, 1e9))  # after two learning batches
    said: list[str] = []
    clock = CompileClock()
    progress = Progress(1_000, 0, 1, CompileClocks({"the learner's step": clock}), said.append, enabled=False)
    progress.after_batch(updates=0, frames=10, returns=(1.0, float("nan")))  # warm-up: no estimate
    t0 = time.perf_counter()
    progress.after_batch(updates=1, frames=20, returns=(1.0, float("nan")))  # the rate starts here
    t0_after = time.perf_counter()
    time.sleep(0.3)
    clock.seconds += 0.26  # of the 0.3 s, 0.26 s were the compile of the first learning steps
    progress.after_batch(updates=2, frames=30, returns=(1.0, float("nan")))
    assert said == [
        "compiled the learner's step in 0.3 s (torch.compile: once per graph; compile.compile=false "
        "runs eager)"
    ]  # one batch since the rate started: no estimate yet
    t1_before = time.perf_counter()
    progress.after_batch(updates=3, frames=40, returns=(1.0, 2.0))
    t1 = time.perf_counter()
    assert len(said) == 2 and said[1].startswith("estimate: ")
    found = re.search(r"estimate: ([\d,.]+) frames/s over 2 learning batches", said[1])
    assert found is not None, said[1]
    rate = float(found.group(1).replace(",", ""))
    # 20 frames over the wall time since the rate started, less the 0.26 s of compiling; that wall
    # time lies between what passed between the two calls and what passed around them
    assert 20 / (t1 - t0 - 0.26) - 1 <= rate <= 20 / (t1_before - t0_after - 0.26) + 1, said[1]
    progress.after_batch(updates=400, frames=900, returns=(1.0, 2.0))
    assert len(said) == 2  # once per run
    progress.close()


def test_the_compile_line_names_every_part_the_run_compiled_and_sums_their_seconds():
    """A DDPG run compiles its act and its learner's step: one line names both, with the sum."""
    said: list[str] = []
    step, act = CompileClock(), CompileClock()
    clocks = CompileClocks({"the learner's step": step, "the policy's act": act})
    progress = Progress(1_000, 0, 1, clocks, said.append, enabled=False)
    act.seconds, step.seconds = 2.0, 30.5
    progress.after_batch(updates=1, frames=10, returns=(1.0, float("nan")))
    assert said == [
        "compiled the learner's step and the policy's act in 32.5 s (torch.compile: once per graph; "
        "compile.compile=false runs eager)"
    ]
    progress.close()
