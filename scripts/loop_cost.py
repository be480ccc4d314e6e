"""Seconds per training iteration for uniform / PER / oracle / Imp-PER, side by side in one process.

The paper's Table 4 split, on the trainers' own pipeline (CartPole-v1, DDQN MLP, default config):
one trainer per replay kind is built in this process, each buffer is filled by its collector, then
rounds of ``--updates`` training steps (``OffPolicyTrainer.train_step``: schedule, sample, learner,
priority update) alternate between the kinds, the order rotating each round. Per round and kind
it records the wall time per step and TorchRL ``timeit``'s split; it reports medians over rounds
and the median of per-round ratios to PER. Imp-PER's sweeps (every K steps) are inside
``sum_model``; the script also reports the total without it (the O(1) per-step cost).

    python scripts/loop_cost.py --rounds 15 --updates 200 --batch-sizes 32 256
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torchrl
from hydra import compose, initialize_config_dir
from torchrl import timeit

from torchrl_impper.train import CONFIG_DIR
from torchrl_impper.trainers.loop import OffPolicyTrainer

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("uniform", "per", "oracle", "impper")
PARTS = ("sample", "priority_update", "learner", "sum_model")


def build(kind: str, batch_size: int, fill: int, run_dir: Path) -> OffPolicyTrainer:
    overrides = [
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--fill", type=int, default=10_000, help="transitions in each memory")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[32, 256])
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
        "machine": {
            "platform": platform.platform(),
            "cores": os.cpu_count(),
            "load_average_before": os.getloadavg(),
        },
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "torchrl": torchrl.__version__,
        },
        "torch_threads": torch.get_num_threads(),
        "batch_sizes": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for batch_size in args.batch_sizes:
            trainers = {
                kind: build(kind, batch_size, args.fill, Path(tmp) / f"{kind}{batch_size}") for kind in KINDS
            }
            results["batch_sizes"][str(batch_size)] = measure(trainers, args.rounds, args.updates)
            for trainer in trainers.values():
                trainer.collector.shutdown()
    results["machine"]["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    for batch_size, summary in results["batch_sizes"].items():
        print(f"batch {batch_size}: ms per step: total / without sum model / sample / priority update /")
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
