"""Where a training run's time goes: py-spy samples of the trainer's loop, summed by part.

Builds the trainer the way ``impper-train`` does (the composed Hydra config, ``Run``),
trains past the warm-up and any ``torch.compile`` untimed, then has ``py-spy record`` sample this
process for ``--seconds`` while the loop goes on, and sums the samples by the part of the data path
each falls in (the innermost listed frame of each stack wins, so a part excludes the parts it calls;
"other" is the loop's own code and whatever no part names). A benchmark, not a test::

    python scripts/benchmarks/profile_train.py --overrides replay=uniform \\
        --out results/profile_train/profile_cartpole.json
    python scripts/benchmarks/profile_train.py \\
        --overrides experiment=paper_mujoco env=walker2d replay=impper \\
        --learning-starts 2000 --out results/profile_train/profile_walker_impper.json

py-spy (``pip install py-spy``) must be allowed to read this process (root, or ptrace permitted).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import torch

from torchrl_impper.analysis import environment
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
# (part, the frames that mark it: "function file" as py-spy names them, the frame it must be called
# under or None); the innermost marked frame of a stack names its part
COLLECTOR = "Collector.rollout _single.py"
FRAMES = "FrameCollector.rollout frame_collector.py"
PARTS = (
    ("env step (TorchRL env, its transforms, gymnasium)", ("EnvBase.step common.py",), COLLECTOR),
    ("policy forward (collector)", ("TensorDictSequential.forward sequence.py",), COLLECTOR),
    ("collector plumbing", (COLLECTOR, "Collector.iterator _single.py"), None),
    ("gymnasium step (FrameCollector)", ("TimeLimit.step common.py",), FRAMES),
    (
        "policy (FrameCollector's act)",
        ("EpsilonGreedyAct.__call__ dqn.py", "OrnsteinUhlenbeckAct.__call__ ddpg.py"),
        FRAMES,
    ),
    ("policy (FrameCollector's TensorDict policy)", ("TensorDictSequential.forward sequence.py",), FRAMES),
    ("FrameCollector's own work (the carried step, the batch)", (FRAMES, "FrameCollector.__iter__"), None),
    (
        "replay extend (writer, storage)",
        ("ReplayBuffer.extend", "TensorDictReplayBuffer.extend", "extend_in_place writer.py"),
        None,
    ),
    ("schedule (sweeps, predictions)", ("ImpPERSchedule.step", "RealPrioritySchedule.step"), None),
    ("replay sample", ("TensorDictReplayBuffer.sample tensordict.py",), None),
    ("priority update", ("TensorDictReplayBuffer.update_tensordict_priority",), None),
    ("optimizer step", ("Optimizer.profile_hook_step.<locals>.wrapper optimizer.py",), None),
    ("loss backward (autograd)", ("Tensor.backward _tensor.py",), None),
    ("loss forward and clipping (GradientStep)", ("GradientStep.__call__ update.py",), None),
    ("the fused step: loss, gradients, clip, Adam (FusedStep)", ("FusedStep.__call__ fused_step.py",), None),
    (
        "the fused replay step: draw, gather, loss, gradients, clip, Adam, priority write (FusedReplayStep)",
        ("FusedReplayStep.__call__ fused_replay.py",),
        None,
    ),
    ("target update", ("ForeachSoftUpdate.step", "ForeachHardUpdate.step"), None),
    ("metrics, logging", ("Run._periodic_metrics", "Run._log"), None),
)


def frame_name(frame: str) -> str:
    """py-spy's ``function (path/file.py:line)`` as ``function file.py``."""
    function, _, where = frame.partition(" (")
    return f"{function} {where.split(':')[0].rsplit('/', 1)[-1]}" if where else function


def part_of(stack: list[str]) -> str:
    for depth in range(len(stack) - 1, -1, -1):  # innermost first
        for part, markers, within in PARTS:
            if any(stack[depth].startswith(marker) for marker in markers) and (
                within is None or any(frame.startswith(within) for frame in stack[:depth])
            ):
                return part
    return "other"


def summarize(raw: Path) -> dict[str, float]:
    counts: Counter[str] = Counter()
    for line in raw.read_text().splitlines():
        stack, _, samples = line.rpartition(" ")
        names = [frame_name(frame) for frame in stack.split(";")]
        if not any(name.startswith("Run.iteration") or "Collector" in name for name in names):
            continue  # another thread (tqdm's monitor, torch's compile workers)
        counts[part_of(names)] += int(samples)
    total = sum(counts.values())
    return {part: counts[part] / total for part in sorted(counts, key=counts.get, reverse=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--overrides", nargs="*", default=[], help="Hydra overrides, as impper-train takes them"
    )
    parser.add_argument("--learning-starts", type=int, default=None)
    parser.add_argument("--warmup-batches", type=int, default=300, help="learning batches before sampling")
    parser.add_argument("--seconds", type=int, default=40)
    parser.add_argument("--rate", type=int, default=200, help="py-spy samples per second")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    overrides = [
        *args.overrides,
        "progress=false",
        "eval.every_frames=1000000000",
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "collector.total_frames=100000000",
    ]
    if args.learning_starts is not None:
        overrides.append(f"collector.init_random_frames={args.learning_starts}")
    cfg = compose_job(overrides)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Run(cfg, Path(tmp) / "run")
        trainer.start_cadence()
        batches = iter(trainer.parts.collection.batches())
        while trainer.counters.updates < args.warmup_batches * cfg.collector.updates_per_batch:
            trainer.iteration(next(batches))
        raw = Path(tmp) / "profile.txt"
        spy = subprocess.Popen(
            ["py-spy", "record", "--pid", str(os.getpid()), "--duration", str(args.seconds),
             "--rate", str(args.rate), "--format", "raw", "--nonblocking", "-o", str(raw)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        frames, start = trainer.counters.frames, time.perf_counter()
        while spy.poll() is None:
            trainer.iteration(next(batches))
        seconds = time.perf_counter() - start
        if spy.returncode != 0 or not raw.exists():
            sys.exit(f"py-spy failed (exit {spy.returncode}): is it installed and allowed to attach?")
        shares = summarize(raw)
        rate = (trainer.counters.frames - frames) / seconds
        trainer.close()
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(),
        "torch_threads": torch.get_num_threads(),
        "overrides": overrides,
        "env_steps_per_s_while_sampled": rate,
        "note": "py-spy's sampling slows the process a little; the shares are of the loop thread's samples",
        "shares": shares,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"{rate:.0f} env steps/s while sampled")
    for part, share in shares.items():
        print(f"{100 * share:5.1f}%  {part}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
