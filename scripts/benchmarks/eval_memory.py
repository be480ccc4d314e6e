"""Peak resident memory of one greedy evaluation episode, short against long, streamed against
TorchRL's ``env.rollout`` (issue #46).

Each (way, steps) pair runs in a fresh process: it builds the trainer of the paper's Atari preset
as the issue ran it (``experiment=paper_atari env=breakout replay=per replay.capacity=1000``,
``eval.episodes=1``), reads its peak RSS (``VmHWM``), runs one evaluation episode of at most
``steps`` steps with the trainer's eval env and greedy policy, and reads the peak again.
``evaluate`` is ``Run.evaluate`` (streamed:
:func:`~torchrl_impper.trainers.evaluation.greedy_episode`); ``rollout`` is what it ran before,
``env.rollout(steps, policy, auto_cast_to_device=True)``, which keeps every step. The untrained
greedy policy on Breakout never launches the ball, so it loses no life and the episode runs to its
cap (the ``rollout`` runs record the steps; the streamed episode is the same episode,
``tests/integration/test_evaluation.py``). The result is the growth of the peak from the short to
the long episode, per way.

    python scripts/benchmarks/eval_memory.py                          # 100 against 3,000 steps, both ways
    python scripts/benchmarks/eval_memory.py --steps 100 1000 --ways evaluate --out /tmp/eval_memory.json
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
from pathlib import Path

import torch
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.machine import rss_bytes
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
PRESET = (  # the command
    "experiment=paper_atari",
    "env=breakout",
    "replay=per",
    "replay.capacity=1000",
    "collector.total_frames=7000",
    "collector.init_random_frames=6900",
    "eval.episodes=1",
)
WAYS = ("evaluate", "rollout")


def one_episode(way: str, trainer: Run) -> dict[str, float]:
    """Runs the trainer's evaluation (one episode, at most ``eval.max_steps`` steps) ``way``:
    ``evaluate``, ``Run.evaluate``; ``rollout``, the ``env.rollout`` it ran before (which
    also gives the steps the episode took)."""
    if way == "evaluate":
        return {"return": trainer.evaluate()}
    trainer.eval_env.set_seed(trainer.cfg.seed + trainer.cfg.eval.reseed_stride)  # evaluation 1's seed
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = trainer.eval_env.rollout(
            trainer.cfg.eval.max_steps, trainer.agent.greedy_policy, auto_cast_to_device=True
        )
    return {"return": float(rollout["next", "episode_reward"][-1]), "steps": rollout.shape[-1]}


def measure_one(way: str, steps: int) -> dict[str, float]:
    """In this process: the peak RSS after building the preset's trainer and after one episode."""
    if way not in WAYS:
        raise ValueError(f"way must be one of {WAYS}, got {way!r}")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Run(compose_job([*PRESET, f"eval.max_steps={steps}"]), Path(tmp))
        built = rss_bytes()["peak_rss_bytes"]
        start = time.perf_counter()
        episode = one_episode(way, trainer)
        seconds = time.perf_counter() - start
        peak = rss_bytes()["peak_rss_bytes"]
        trainer.close()
    return {**episode, "peak_after_build_mb": built / 2**20, "peak_mb": peak / 2**20, "seconds": seconds}


def measure(way: str, steps: int) -> dict[str, float]:
    """:func:`measure_one` in a fresh process (peaks do not carry over from another episode)."""
    proc = subprocess.run(
        [sys.executable, __file__, "--one", way, str(steps)], capture_output=True, text=True, check=False
    )
    if proc.returncode:
        raise RuntimeError(f"{way} {steps} steps failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def growth(runs: dict[str, dict[str, float]], short: int, long: int) -> float:
    """MB the peak RSS grew from the ``short``- to the ``long``-step episode."""
    return runs[str(long)]["peak_mb"] - runs[str(short)]["peak_mb"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", nargs=2, type=int, default=[100, 3000], metavar=("SHORT", "LONG"))
    parser.add_argument("--ways", nargs="+", default=list(WAYS), choices=WAYS)
    parser.add_argument("--one", nargs=2, metavar=("WAY", "STEPS"), help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "eval_memory" / "eval_memory.json")
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure_one(args.one[0], int(args.one[1]))))
        return
    short, long = args.steps
    if not 0 < short < long:
        parser.error(f"--steps needs 0 < SHORT < LONG, got {short} {long}")
    machine = environment()  # the load average before the runs; load_average_after, after
    runs = {way: {str(n): measure(way, n) for n in (short, long)} for way in args.ways}
    grown = {way: growth(runs[way], short, long) for way in args.ways}
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": machine,
        "preset": list(PRESET),
        "runs": runs,
        "peak_growth_mb": grown,
        "load_average_after": os.getloadavg(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    for way, mb in grown.items():
        print(f"{way}: peak RSS {mb:+.0f} MB from a {short}- to a {long}-step episode")


if __name__ == "__main__":
    main()
