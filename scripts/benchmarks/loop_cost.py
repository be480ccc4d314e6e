"""Seconds per training iteration for uniform / PER / native PER / oracle / Imp-PER (and the rank
schemes, ``per_rank`` / ``impper_rank``), side by side.

The paper's Table 4 split, on the trainers' own pipeline, for each case ``<task>:<batch>``
(``cartpole``: the default DDQN MLP config; ``pong``: the Nature-CNN on Atari frames): one trainer
per replay kind is built in this process, each buffer is filled by its collector, then rounds of
``--updates`` training steps (``Run.train_step``: schedule, sample, learner, priority
update) alternate between the kinds, the order rotating each round. Per round and kind it records
the wall time per step and TorchRL ``timeit``'s split; it reports medians over rounds and the
median of per-round ratios to PER, to native PER and to rank-based PER (those measured).

``native_per`` is TorchRL's own PER path, the baseline a user of plain TorchRL compares with: the
``per`` trainer with its loss unwrapped, TorchRL's ``DQNLoss`` reading ``priority_weight`` itself
(``use_prioritized_weights=True``, ``reduction="mean"``); ``per`` runs PER through
``ImpPERLoss(correction="per")``. ``scripts/benchmarks/native_cost.py`` measures the same baseline in a plain
TorchRL loop without the trainer.

Imp-PER's sweeps (``impper`` and ``impper_rank``): the first step (untimed, before the rounds)
sweeps; inside the rounds the schedule only counts and predicts, and one sweep + refit
(``schedule.refit()``, what a sweep step runs) is timed apart, ``--sweep-repeats`` times per
``--sweep-fractions`` value. The row ``<kind>+sweep`` adds the median sweep / K
(``replay.refit_every``) to every round: the sweep amortised per step. The oracle's refreshes
(every R steps) stay inside its rounds.

    python scripts/benchmarks/loop_cost.py --rounds 21 --updates 200 --cases cartpole:32 cartpole:256
    python scripts/benchmarks/loop_cost.py --rounds 9 --updates 50 --cases pong:32 \
        --out results/loop_cost/loop_cost_pong.json
    python scripts/benchmarks/loop_cost.py --cases pong:32 --kinds per native_per impper \
        --sweep-fractions 1 0.3 0.1
    python scripts/benchmarks/loop_cost.py --device cuda --cases pong:32 \
        --kinds per native_per impper  # on a GPU
    python scripts/benchmarks/loop_cost.py --cases cartpole:32 cartpole:256 --kinds per per_rank impper_rank \
        --out results/loop_cost/loop_cost_rank.json                                          # issue #36
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from torchrl import timeit

from torchrl_impper.analysis import environment
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
KINDS = ("uniform", "per", "native_per", "oracle", "impper", "per_rank", "impper_rank")
SWEEPING = ("impper", "impper_rank")  # the kinds whose schedule sweeps: timed apart, as <kind>+sweep
PARTS = ("sample", "priority_update", "learner", "sum_model")
BASES = ("per", "native_per", "per_rank")  # the kinds every row's per-round ratio is taken to
NEVER = 10**15  # a refit period no round reaches
# The oracle refreshes every 10 steps on CartPole; a 10,000-frame CNN sweep every 10 steps would be
# the whole measurement on Pong, so there it refreshes every 100.
TASKS = {"cartpole": [], "pong": ["env=pong", "replay.refresh_every=100"]}


def build(kind: str, task: str, batch_size: int, fill: int, run_dir: Path, device: str) -> Run:
    overrides = [
        *TASKS[task],
        f"replay={'per' if kind == 'native_per' else kind}",
        f"replay.batch_size={batch_size}",
        f"device={device}",
        "progress=false",
        f"collector.init_random_frames={fill}",
        "compile.compile=false",  # eager, as the committed results (the native_per swap needs it)
    ]
    trainer = Run(compose_job(overrides), run_dir)
    if kind == "native_per":  # TorchRL's own PER path: the inner loss reads priority_weight itself
        inner = trainer.agent.loss.loss_module
        inner.use_prioritized_weights, inner.reduction = True, "mean"
        trainer.agent.loss = inner
    trainer.agent.loss.report_diagnostics = False  # as the trainer runs every step but the logged one
    for data in trainer.collector:  # random-action frames only: fill the memory
        trainer.replay.extend(data.reshape(-1))
        if len(trainer.replay) >= fill:
            break
    trainer.train_step()  # untimed: Imp-PER's first schedule step is its first sweep
    if kind in SWEEPING:
        trainer.schedule.refit_every = NEVER  # later sweeps are timed apart (module doc)
    return trainer


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure(trainers: dict[str, Run], rounds: int, updates: int) -> dict[str, dict]:
    times = {kind: {"total": [], **{part: [] for part in PARTS}} for kind in trainers}
    kinds = list(trainers)
    for r in range(rounds):
        for kind in kinds[r % len(kinds) :] + kinds[: r % len(kinds)]:
            device = trainers[kind].device
            timeit.erase()
            synchronize(device)
            start = time.perf_counter()
            for _ in range(updates):
                trainers[kind].train_step()
            synchronize(device)
            times[kind]["total"].append((time.perf_counter() - start) / updates)
            split = timeit.todict(percall=True)
            for part in PARTS:
                times[kind][part].append(split[part])
    return times


def median_ratio(numerator: list[float], denominator: list[float]) -> float:
    return statistics.median(a / b for a, b in zip(numerator, denominator, strict=True))


def summarize(times: dict[str, dict[str, list[float]]]) -> dict[str, dict]:
    summary = {}
    for kind, parts in times.items():
        without_schedule = [t - s for t, s in zip(parts["total"], parts["sum_model"], strict=True)]
        row = {
            "median_seconds": {part: statistics.median(v) for part, v in parts.items()},
            "median_seconds_without_sum_model": statistics.median(without_schedule),
            "iterations_per_second": 1.0 / statistics.median(parts["total"]),
            "rounds_total_seconds": parts["total"],
        }
        for base in BASES:
            if base in times:
                row[f"ratio_to_{base}"] = median_ratio(parts["total"], times[base]["total"])
        summary[kind] = row
    return summary


def sweep_cost(trainer: Run, fractions: list[float], repeats: int) -> dict[str, dict]:
    """Median seconds of one Imp-PER sweep + refit at each ``sweep_fraction``, and per step at K."""
    schedule, k = trainer.schedule, trainer.cfg.replay.refit_every
    configured = schedule.sweep_fraction
    out = {}
    for fraction in fractions:
        schedule.sweep_fraction = fraction
        seconds = []
        for _ in range(repeats):
            synchronize(trainer.device)
            start = time.perf_counter()
            schedule.refit()
            synchronize(trainer.device)
            seconds.append(time.perf_counter() - start)
        median = statistics.median(seconds)
        swept = len(trainer.replay) if fraction == 1 else int(schedule.draw_subset().numel())
        out[f"{fraction:g}"] = {
            "seconds": median,
            "rounds_seconds": seconds,
            "refit_every": k,
            "amortised_per_step": median / k,
            "swept_items": swept,
            "items_per_second": swept / median,
        }
    schedule.sweep_fraction = configured
    return out


def amortise(
    summary: dict[str, dict], times: dict[str, dict], sweeps: dict[str, dict], fraction: float, kind: str
) -> None:
    """Adds ``<kind>+sweep``: each round of the sweeping ``kind`` plus the sweep / K at the
    schedule's own ``sweep_fraction``; and, for every measured fraction, the amortised sweep as a
    share of a step."""
    step = summary[kind]["median_seconds"]["total"]
    for sweep in sweeps.values():
        sweep["fraction_of_step"] = sweep["amortised_per_step"] / (step + sweep["amortised_per_step"])
    per_step = sweeps[f"{fraction:g}"]["amortised_per_step"]
    amortised = [t + per_step for t in times[kind]["total"]]
    row = {
        "median_seconds": {"total": statistics.median(amortised)},
        "iterations_per_second": 1.0 / statistics.median(amortised),
        "rounds_total_seconds": amortised,
        "sweep_fraction": fraction,
    }
    for base in BASES:
        if base in times:
            row[f"ratio_to_{base}"] = median_ratio(amortised, times[base]["total"])
    summary[f"{kind}+sweep"] = row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--fill", type=int, default=10_000, help="transitions in each memory")
    parser.add_argument("--cases", nargs="+", default=["cartpole:32", "cartpole:256"], help="<task>:<batch>")
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    parser.add_argument("--device", default="cpu", help="the trainers' device (cuda: on a GPU)")
    parser.add_argument("--sweep-fractions", nargs="+", type=float, default=[1.0], help="Imp-PER sweep costs")
    parser.add_argument("--sweep-repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "loop_cost" / "loop_cost.json")
    args = parser.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available on this machine")
    torch.set_num_threads(1)
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(),
        "device": args.device,
        "device_name": torch.cuda.get_device_name(args.device) if args.device.startswith("cuda") else None,
        "torch_threads": torch.get_num_threads(),
        "cases": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            task, batch = case.split(":")
            trainers = {
                kind: build(kind, task, int(batch), args.fill, Path(tmp) / f"{kind}{case}", args.device)
                for kind in args.kinds
            }
            times = measure(trainers, args.rounds, args.updates)
            summary = summarize(times)
            for kind in (k for k in SWEEPING if k in trainers):
                configured = trainers[kind].schedule.sweep_fraction
                fractions = list(dict.fromkeys([configured, *args.sweep_fractions]))
                sweeps = sweep_cost(trainers[kind], fractions, args.sweep_repeats)
                summary[kind]["sweep"] = sweeps
                amortise(summary, times, sweeps, configured, kind)
            results["cases"][case] = summary
            for trainer in trainers.values():
                trainer.collector.shutdown()
    results["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print(markdown(results))


def markdown(results: dict) -> str:
    lines = []
    for case, summary in results["cases"].items():
        sweeps = [
            (kind, f, s) for kind in SWEEPING for f, s in summary.get(kind, {}).get("sweep", {}).items()
        ]
        for kind, fraction, sweep in sweeps:
            lines.append(
                f"{case}: {kind} sweep + refit at f={fraction}: {sweep['seconds']:.3f} s "
                f"({sweep['items_per_second']:.0f} items/s), "
                f"{1e3 * sweep['amortised_per_step']:.3f} ms/step at K={sweep['refit_every']} "
                f"({100 * sweep['fraction_of_step']:.1f}% of a step)"
            )
        lines += [
            f"{case} on {results['device']}: ms per step (total / sample / priority update / learner / "
            "sum model), iterations/s, median per-round ratio to PER, native PER and rank-based PER",
        ]
        for kind, row in summary.items():
            ms = {k: 1e3 * v for k, v in row["median_seconds"].items()}
            split = " / ".join(f"{ms[p]:.3f}" for p in PARTS if p in ms)
            ratios = "  ".join(
                f"{base} x{row[f'ratio_to_{base}']:.3f}" for base in BASES if f"ratio_to_{base}" in row
            )
            lines.append(
                f"  {kind:12s} {ms['total']:.3f}{' / ' + split if split else ''}  "
                f"{row['iterations_per_second']:.1f} it/s  {ratios}"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
