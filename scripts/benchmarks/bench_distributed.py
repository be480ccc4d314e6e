"""Local vs Ray mode on this machine: collection, learning, and a remote sample + priority update.

Three modes of the same config (CartPole-v1, Imp-PER Double DQN, ``impper-train`` defaults):
``local`` (one in-process collector and buffer), ``ray_1`` and ``ray_2`` (the buffer in a Ray
actor, 1 or 2 TorchRL Ray collector workers writing into it), on one private Ray instance
(``--num-cpus`` CPUs, loopback, workers reserving ``--worker-cpus`` each so every mode's actors
fit at once). Side by side in one process, the order of the modes rotating each round:

* ``collect``: frames per second of the collector alone (each batch stored; no learning);
* ``sample_update``: seconds per ``replay.sample()`` + ``replay.update_tensordict_priority()``
  on the same filled memory (``--fill`` items), the learner-side cost of a remote memory;
* ``train``: a fresh ``Run.train()`` of ``--train-frames`` frames per mode, in each
  of ``--train-rounds`` rounds (collection, ``updates_per_batch`` updates per batch, sweeps, the
  final checkpoint): frames/s and updates/s end to end, and the seconds to build it (Ray
  workers start).

``--frames-per-batch`` (default 10, the trainer's) sets the frames per collector batch, split
evenly among the workers; ``--train-rounds 0`` skips the training runs.

Medians over rounds, and medians of per-round ratios to ``local``.

    python scripts/benchmarks/bench_distributed.py
    python scripts/benchmarks/bench_distributed.py --frames-per-batch 100 --train-rounds 0 \
        --out results/bench_distributed/bench_distributed_fpb100.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import ray
import torch

from torchrl_impper.analysis import environment
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
MODES = {
    "local": [],
    "ray_1": ["collector.backend=ray", "collector.num_workers=1", "replay.backend=ray"],
    "ray_2": ["collector.backend=ray", "collector.num_workers=2", "replay.backend=ray"],
}


def config(mode: str, args: argparse.Namespace, *extra: str):
    overrides = [
        *MODES[mode],
        f"ray.worker_cpus={args.worker_cpus}",
        "ray.log_to_driver=false",
        "progress=false",
        "eval.stop_return=null",
        f"collector.frames_per_batch={args.frames_per_batch}",
        "compile.compile=false",  # eager, as the committed results
        *extra,
    ]
    return compose_job(overrides)


def rotate(names: list[str], r: int) -> list[str]:
    return names[r % len(names) :] + names[: r % len(names)]


def live_trainers(args: argparse.Namespace, root: Path) -> dict[str, tuple[Run, object]]:
    """One trainer per mode with a collector that never ends, and its memory filled."""
    live = {}
    for mode in MODES:
        cfg = config(
            mode, args, "collector.total_frames=100_000_000", f"collector.init_random_frames={args.fill}"
        )
        trainer = Run(cfg, root / mode)
        batches = iter(trainer.collector)
        while len(trainer.replay) < args.fill:
            store(trainer, next(batches))
        live[mode] = (trainer, batches)
    return live


def store(trainer: Run, data) -> None:
    if data is not None:  # None: the Ray workers wrote the batch into the replay actor
        trainer.replay.extend(data.reshape(-1))


def measure_live(live: dict, args: argparse.Namespace) -> dict[str, dict[str, list[float]]]:
    times = {mode: {"collect_fps": [], "sample_update_s": []} for mode in live}
    for r in range(args.rounds):
        for mode in rotate(list(live), r):
            trainer, batches = live[mode]
            start = time.perf_counter()
            for _ in range(args.collect_batches):
                store(trainer, next(batches))
            frames = args.collect_batches * trainer.cfg.collector.frames_per_batch
            times[mode]["collect_fps"].append(frames / (time.perf_counter() - start))
            start = time.perf_counter()
            for _ in range(args.sample_updates):
                batch = trainer.replay.sample()
                batch["td_error"] = torch.rand(batch.shape[0])
                trainer.replay.update_tensordict_priority(batch)
            times[mode]["sample_update_s"].append((time.perf_counter() - start) / args.sample_updates)
    return times


def measure_training(args: argparse.Namespace, root: Path) -> dict[str, dict[str, list[float]]]:
    times = {mode: {"train_fps": [], "train_ups": [], "startup_s": []} for mode in MODES}
    extra = [
        f"collector.total_frames={args.train_frames}",
        "collector.init_random_frames=200",
        f"eval.every_frames={args.train_frames}",
        "eval.episodes=1",
        "eval.max_steps=50",
        f"logger.every_frames={args.train_frames}",
        "checkpoint.every_frames=0",
    ]
    for r in range(args.train_rounds):
        for mode in rotate(list(MODES), r):
            start = time.perf_counter()
            trainer = Run(config(mode, args, *extra), root / f"train_{mode}_{r}")
            built = time.perf_counter()
            trainer.train()
            wall = time.perf_counter() - built
            trainer.close()
            times[mode]["startup_s"].append(built - start)
            times[mode]["train_fps"].append(trainer.counters.frames / wall)
            times[mode]["train_ups"].append(trainer.counters.updates / wall)
    return times


def summarise(times: dict[str, dict[str, list[float]]]) -> dict[str, dict]:
    out = {}
    for mode, metrics in times.items():
        out[mode] = {name: statistics.median(values) for name, values in metrics.items()}
        out[mode]["ratio_to_local"] = {
            name: statistics.median(a / b for a, b in zip(values, times["local"][name], strict=True))
            for name, values in metrics.items()
        }
        out[mode]["rounds"] = metrics
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--fill", type=int, default=2_000, help="items in the memory before measuring")
    parser.add_argument("--collect-batches", type=int, default=50, help="collector batches per round")
    parser.add_argument("--sample-updates", type=int, default=100, help="sample + update calls per round")
    parser.add_argument("--train-rounds", type=int, default=3, help="training runs per mode")
    parser.add_argument("--train-frames", type=int, default=800, help="frames per training run")
    parser.add_argument("--frames-per-batch", type=int, default=10)
    parser.add_argument("--num-cpus", type=int, default=2)
    parser.add_argument("--worker-cpus", type=float, default=0.5)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "bench_distributed" / "bench_distributed.json"
    )
    args = parser.parse_args()

    torch.set_num_threads(1)
    ray.init(
        num_cpus=args.num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False
    )
    with tempfile.TemporaryDirectory() as tmp:
        live = live_trainers(args, Path(tmp))
        live_times = measure_live(live, args)
        for trainer, _ in live.values():
            trainer.close()
        train_times = measure_training(args, Path(tmp)) if args.train_rounds else {}
    ray.shutdown()
    results = {
        "command": "python scripts/benchmarks/bench_distributed.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
        "environment": environment("ray"),
        "torch_threads": 1,
        "config": "impper-train defaults (CartPole-v1, Imp-PER DDQN, batch 32, 10 updates per batch), "
        f"{args.frames_per_batch} frames per collector batch",
        "live": summarise(live_times),
        "train": summarise(train_times) if args.train_rounds else {},
    }
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    for section in ("live", "train"):
        for mode, row in results[section].items():
            print(section, mode, {k: round(v, 5) for k, v in row.items() if isinstance(v, float)})


if __name__ == "__main__":
    main()
