"""Seconds per training iteration for uniform / PER / oracle / Imp-PER, side by side in one process.

The paper's Table 4 split, on the trainers' own pipeline, for each case ``<task>:<batch>``
(``cartpole``: the default DDQN MLP config; ``pong``: the Nature-CNN on Atari frames): one trainer
per replay kind is built in this process, each buffer is filled by its collector, then rounds of
``--updates`` training steps (``OffPolicyTrainer.train_step``: schedule, sample, learner, priority
update) alternate between the kinds, the order rotating each round. Per round and kind it records
the wall time per step and TorchRL ``timeit``'s split; it reports medians over rounds and the
median of per-round ratios to PER. Imp-PER's sweeps (every K steps) fall inside ``sum_model``; the
script reports the total without it (the O(1) per-step cost) and, separately, the median time of
a full sweep + refit and that time divided by K (the sweep amortised per step).

    python scripts/loop_cost.py --rounds 21 --updates 200 --cases cartpole:32 cartpole:256
    python scripts/loop_cost.py --rounds 9 --updates 50 --cases pong:32 --out docs/results/loop_cost_pong.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torchrl import timeit

from torchrl_impper.analysis import environment
from torchrl_impper.train import CONFIG_DIR
from torchrl_impper.trainers.loop import OffPolicyTrainer

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("uniform", "per", "oracle", "impper")
PARTS = ("sample", "priority_update", "learner", "sum_model")
# The oracle refreshes every 10 steps on CartPole; a 10,000-frame CNN sweep every 10 steps would be
# the whole measurement on Pong, so there it refreshes every 100.
TASKS = {"cartpole": [], "pong": ["env=pong", "replay.refresh_every=100"]}


def build(kind: str, task: str, batch_size: int, fill: int, run_dir: Path) -> OffPolicyTrainer:
    overrides = [
        *TASKS[task],
        f"replay={kind}",
        f"replay.batch_size={batch_size}",
        "progress=false",
        f"collector.init_random_frames={fill}",
    ]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        trainer = OffPolicyTrainer(compose(config_name="config", overrides=overrides), run_dir)
    trainer.agent.loss.report_diagnostics = False  # as the trainer runs every step but the logged one
    for data in trainer.collector:  # random-action frames only: fill the memory
        trainer.replay.extend(data.reshape(-1))
        if len(trainer.replay) >= fill:
            break
    return trainer


def measure(trainers: dict[str, OffPolicyTrainer], rounds: int, updates: int) -> dict[str, dict]:
    times = {kind: {"total": [], **{part: [] for part in PARTS}} for kind in trainers}
    kinds = list(trainers)
    for r in range(rounds):
        for kind in kinds[r % len(kinds) :] + kinds[: r % len(kinds)]:
            timeit.erase()
            start = time.perf_counter()
            for _ in range(updates):
                trainers[kind].train_step()
            times[kind]["total"].append((time.perf_counter() - start) / updates)
            split = timeit.todict(percall=True)
            for part in PARTS:
                times[kind][part].append(split[part])
    summary = {}
    for kind, parts in times.items():
        without_sweeps = [t - s for t, s in zip(parts["total"], parts["sum_model"], strict=True)]
        summary[kind] = {
            "median_seconds": {part: statistics.median(v) for part, v in parts.items()},
            "median_seconds_without_sum_model": statistics.median(without_sweeps),
            "ratio_to_per": statistics.median(
                a / b for a, b in zip(parts["total"], times["per"]["total"], strict=True)
            ),
            "rounds_total_seconds": parts["total"],
        }
    return summary


def sweep_cost(trainer: OffPolicyTrainer, repeats: int = 3) -> dict[str, float]:
    """Median seconds of one Imp-PER sweep + refit of the full memory, and per step at K."""
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        trainer.replay.sampler.refit(trainer.schedule.sweep())
        seconds.append(time.perf_counter() - start)
    k = trainer.cfg.replay.refit_every
    return {
        "seconds": statistics.median(seconds),
        "refit_every": k,
        "amortised_per_step": statistics.median(seconds) / k,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--fill", type=int, default=10_000, help="transitions in each memory")
    parser.add_argument("--cases", nargs="+", default=["cartpole:32", "cartpole:256"], help="<task>:<batch>")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "loop_cost.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {
        "command": "python scripts/loop_cost.py "
        + " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
            if k != "out"
        ),
        "environment": environment(),
        "torch_threads": torch.get_num_threads(),
        "cases": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            task, batch = case.split(":")
            trainers = {
                kind: build(kind, task, int(batch), args.fill, Path(tmp) / f"{kind}{case}") for kind in KINDS
            }
            results["cases"][case] = measure(trainers, args.rounds, args.updates)
            results["cases"][case]["impper"]["sweep"] = sweep_cost(trainers["impper"])
            for trainer in trainers.values():
                trainer.collector.shutdown()
    results["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    for case, summary in results["cases"].items():
        sweep = summary["impper"]["sweep"]
        amortised = 1e3 * sweep["amortised_per_step"]
        print(f"{case}: Imp-PER sweep + refit {sweep['seconds']:.3f} s, {amortised:.3f} ms/step at K")
        print(f"{case}: ms per step: total / without sum model / sample / priority update /")
        print("  learner / sum model, and the ratio of totals to PER")
        for kind, row in summary.items():
            ms = {k: 1e3 * v for k, v in row["median_seconds"].items()}
            print(
                f"  {kind:8s} {ms['total']:.3f} / {1e3 * row['median_seconds_without_sum_model']:.3f} / "
                f"{ms['sample']:.3f} / {ms['priority_update']:.3f} / {ms['learner']:.3f} / "
                f"{ms['sum_model']:.3f}   x{row['ratio_to_per']:.3f}"
            )


if __name__ == "__main__":
    main()
