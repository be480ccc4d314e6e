"""A stop during an evaluation, a sweep or a compile (issue #46): SIGTERM a few seconds into a long
final evaluation ends the real CLI within seconds, with the signal's exit code and a verified
checkpoint, and the resumed run evaluates the dropped evaluation again and ends as the
uninterrupted run does; SIGTERM during the first compile ends it within seconds too, and the run
resumes from the checkpoint written before that step; a stop in a periodic evaluation is run again
first on resume, and a stop inside an Imp-PER sweep or an oracle refresh is swept again and its
batch finished on resume, exactly."""

from __future__ import annotations

import itertools
import re
import signal
import time
from pathlib import Path

import pytest

from tests.integration.helpers import MEASURED, cli, compose_config, scalars
from tests.integration.test_resume import start
from torchrl_impper.trainers.checksums import checksum_problem
from torchrl_impper.trainers.run import Run

pytestmark = pytest.mark.slow

# Pong (an untrained greedy policy loses points at random no-op starts, so the return depends on
# the global RNG; it loses the game in about 1,000 steps): 200 frames, then the only evaluation,
# three episodes of up to 1,500 steps (about 25 s here)
FINAL = [
    "debug=smoke",
    "env=pong",
    "collector.total_frames=200",
    "eval.every_frames=1000000",
    "eval.episodes=3",
    "eval.max_steps=1500",
    "checkpoint.every_frames=0",
    "logger.every_frames=100",
]


DROPPED = (
    r"evaluation at 200 frames dropped unfinished by signal 15 \(after (?P<episodes>\d) whole episodes and "
    r"(?P<steps>\d+) steps of the next\); it runs again on resume"
)


def deterministic(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if not k.startswith(MEASURED)}


def wait_for_row(path: Path, frames: int, proc, timeout: float = 180) -> None:
    """Waits until ``path`` (a metric CSV) holds the row of ``frames``."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if path.exists() and any(line.startswith(f"{frames},") for line in path.read_text().split()):
            return
        time.sleep(0.05)
    raise AssertionError(f"no row at {frames} frames in {path} (exit {proc.poll()})")


def sigterm_ends_it_within_seconds(proc) -> list[str]:
    """Sends SIGTERM to ``proc``, checks it exits within 10 s with the signal's code, and returns
    the last two lines it printed."""
    sent = time.time()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert time.time() - sent < 10
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    return out.strip().splitlines()[-2:]


def test_sigterm_in_a_long_final_evaluation_stops_within_seconds_and_resumes_exactly(tmp_path):
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    reference = start(straight, args=FINAL)
    victim = start(stopped, args=FINAL)
    # the last batch's metrics are logged before the final evaluation starts
    wait_for_row(stopped / "logs" / "metrics" / "scalars" / "memory" / "rss_bytes.csv", 200, victim)
    time.sleep(5)
    dropped, line = sigterm_ends_it_within_seconds(victim)
    said = re.fullmatch(DROPPED, dropped)
    assert said is not None, dropped
    assert int(said["episodes"]) < 3 and int(said["episodes"]) + int(said["steps"]) > 0
    checkpoint = stopped / "checkpoints" / "checkpoint-000000000200"
    assert line == (
        f"stopped by signal 15 at 200 frames: checkpoint {checkpoint}; "
        f"resume with impper-train hydra.run.dir={stopped} resume=true"
    )
    assert checksum_problem(checkpoint) is None and not (stopped / "finished.json").exists()
    assert not (stopped / "logs" / "metrics" / "scalars" / "eval" / "return.csv").exists()

    proc = cli(f"hydra.run.dir={stopped}", "resume=true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"resume: continuing from {checkpoint} (200 frames)" in proc.stdout
    _, err = reference.communicate(timeout=240)
    assert reference.returncode == 0, err[-2000:]
    metrics = deterministic(scalars(stopped))
    assert metrics == deterministic(scalars(straight))
    assert metrics["eval/return"][0][0] == 200 and metrics["eval/return"][0][1] < 0
    assert (stopped / "finished.json").exists()


# compiled debug=smoke CartPole: the first gradient step (at 110 frames) compiles the learner's step,
# 6 s or more here; Inductor's caches off, so that the second run compiles as long as the first
COMPILED = ["debug=smoke", "compile.compile=true", "checkpoint.every_frames=0", "logger.every_frames=100"]


def wait_for_checkpoint(run_dir: Path, proc, timeout: float = 300) -> Path:
    """Waits until ``run_dir`` holds a verified checkpoint (its checksums.json, written last)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        done = sorted((run_dir / "checkpoints").glob("*/checksums.json"))
        if done:
            return done[0].parent
        time.sleep(0.05)
    raise AssertionError(f"no checkpoint in {run_dir} (exit {proc.poll()})")


def test_sigterm_during_the_first_compile_stops_within_seconds_and_resumes_exactly(tmp_path, monkeypatch):
    """The run checkpoints before its first gradient step, which compiles; a SIGTERM half a
    second later ends the compile and the run within seconds, saves nothing more, and the resumed
    run (compiling again) ends as the uninterrupted run does."""
    monkeypatch.setenv("TORCHINDUCTOR_FORCE_DISABLE_CACHES", "1")
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    reference = start(straight, args=COMPILED)
    victim = start(stopped, args=COMPILED)
    checkpoint = wait_for_checkpoint(stopped, victim)
    assert checkpoint.name == "checkpoint-000000000110"  # the first learning batch, before its step
    time.sleep(0.5)
    given_up, line = sigterm_ends_it_within_seconds(victim)
    assert given_up == (
        "torch.compile at gradient step 1 given up by signal 15; the step's state is half-made, so "
        "nothing after the newest checkpoint is saved"
    )
    assert line == (
        f"stopped by signal 15 at 110 frames, in torch.compile: the newest checkpoint {checkpoint} "
        f"(110 frames); resume with impper-train hydra.run.dir={stopped} resume=true"
    )
    assert [p.name for p in (stopped / "checkpoints").iterdir()] == [checkpoint.name]
    assert checksum_problem(checkpoint) is None and not (stopped / "finished.json").exists()

    proc = cli(f"hydra.run.dir={stopped}", "resume=true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"resume: continuing from {checkpoint} (110 frames)" in proc.stdout
    assert "compiled the learner's step" in proc.stdout
    _, err = reference.communicate(timeout=600)
    assert reference.returncode == 0, err[-2000:]
    assert deterministic(scalars(stopped)) == deterministic(scalars(straight))


def stopped_in_evaluation(run_dir: Path, *overrides: str, at_step: int) -> Run:
    """Trains debug=smoke CartPole in this process, stopped as SIGTERM stops it at the
    ``at_step``-th step of its first evaluation (the handler's flag, set at a known step)."""
    trainer = Run(compose_config(*SHORT, *overrides), run_dir)
    taken, step = itertools.count(1), trainer.eval_env.step

    def step_then_stop(td):
        if next(taken) == at_step:
            trainer.request_stop(signal.SIGTERM)
        return step(td)

    trainer.eval_env.step = step_then_stop
    try:
        result = trainer.train()
    finally:
        trainer.close()
    assert (result["status"], result["frames"], result["signal"]) == ("stopped", 200, signal.SIGTERM)
    return trainer


SHORT = ["debug=smoke", "checkpoint.every_frames=0", "logger.every_frames=50"]  # evaluations at 200, 400


def train(run_dir: Path, *overrides: str) -> dict:
    trainer = Run(compose_config(*SHORT, *overrides), run_dir)
    try:
        return trainer.train()
    finally:
        trainer.close()


def test_a_periodic_evaluation_a_stop_dropped_runs_first_on_resume(tmp_path, capsys):
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    assert train(straight)["status"] == "done"
    trainer = stopped_in_evaluation(stopped, at_step=3)
    assert trainer.counters.unfinished_evaluation == 1 and trainer.counters.evaluations == 0
    out = capsys.readouterr().out
    said = re.search(DROPPED, out)
    assert said is not None and (said["episodes"], said["steps"]) == ("0", "3")
    assert "eval/return" not in scalars(stopped)

    assert train(stopped, "resume=true")["status"] == "done"
    assert deterministic(scalars(stopped)) == deterministic(scalars(straight))


@pytest.mark.parametrize("scheme", [("replay=impper",), ("replay=oracle",)])
def test_a_sweep_a_stop_gave_up_is_swept_again_and_its_batch_finished_on_resume(scheme, tmp_path, capsys):
    """The schedule's 20th step (the second gradient step of the batch at 200 frames) sweeps the
    200 items in batches of 64 (an Imp-PER refit, an oracle refresh); the stop comes during the
    first."""
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    assert train(straight, *scheme, "replay.sweep_batch_size=64")["status"] == "done"
    trainer = Run(compose_config(*SHORT, *scheme, "replay.sweep_batch_size=64"), stopped)
    schedule = trainer.schedule
    td_error = schedule.td_error_fn

    def td_error_then_stop(data):
        if schedule.steps == 20:
            trainer.request_stop(signal.SIGTERM)
        return td_error(data)

    schedule.td_error_fn = td_error_then_stop
    try:
        result = trainer.train()
    finally:
        trainer.close()
    assert (result["status"], result["frames"], result["signal"]) == ("stopped", 200, signal.SIGTERM)
    assert trainer.counters.pending_updates == 1 and schedule.steps == 19 and trainer.counters.updates == 19
    said = capsys.readouterr().out
    assert "sweep at gradient step 20 given up by signal 15 (64 of " in said
    assert " items swept); the resumed run sweeps again and finishes the batch\n" in said
    assert "evaluation at 200" not in said  # the batch's evaluation is not reached: it comes on resume

    assert train(stopped, *scheme, "replay.sweep_batch_size=64", "resume=true")["status"] == "done"
    assert deterministic(scalars(stopped)) == deterministic(scalars(straight))
