"""Side-by-side cost of Imp-PER's replay components against TorchRL's ``PrioritizedSampler``.

Everything runs in one process with ``torch.set_num_threads(1)``. Every measurement is a block of
back-to-back calls (garbage collector off) giving a mean per call; the candidates that are
compared are timed alternately in repeated rounds (their order rotates every round), and the
reports are the median over rounds and the median of the per-round ratios.

Measured:

1. ``sample_update``: one training step's replay traffic for memories of ``N`` items and batches
   of ``B``, for a PER buffer (``make_replay_buffer("per")``, TorchRL's ``PrioritizedSampler``)
   and an Imp-PER buffer (``make_replay_buffer("impper")``) holding identical data and identical
   stored priorities, at two levels:

   * ``sampler``: ``sampler.sample(storage, B)`` then ``sampler.update_priority(index, priority)``;
   * ``buffer``: ``rb.sample(B)``, ``batch["td_error"] = priority``,
     ``rb.update_tensordict_priority(batch)``.

   ``sampler_split``: the sampler level's two calls, each timed alone in the same rounds:
   ``sample``, and ``update_priority`` on index batches the sampler drew beforehand (used in turn).

2. ``schedule_step``: ``ImpPERSchedule.step()`` on steps that neither sweep nor refit: one that only
   counts, and one that predicts the sum (``predict_every=1``). All memory sizes are timed in the
   same rounds, and each is compared with the smallest one.
3. ``sweep``: one sweep and refit (``sweep_td_error`` + ``sampler.refit``) of the whole memory,
   against a bare no-grad forward pass of the same DQN loss over the same storage slices (same
   chunk size), and the value network's forward on the observations alone, for context.

``--rank`` times rank-based PER instead (issue #36): ``sample_update`` and ``sampler_split`` for
``per`` (here TorchRL alone, what a TorchRL user runs: its ``PrioritizedSampler`` in a
``TensorDictReplayBuffer`` over a ``LazyTensorStorage`` with its round-robin writer),
``per_rank`` (``RankBasedSampler``) and ``impper_rank`` (``RankImpPERSampler``, which also
publishes its sketch), each against ``per``, with the re-sorts kept out of the timed blocks
(``resort_after`` set past reach); ``resort`` times one ``resort()`` per N and adds its share per
step at the default ``resort_after=1`` (one re-sort per N writes: ``B / N`` re-sorts a step) to
each rank sampler's sampler-level time (``amortised``). The sweep and schedule benchmarks are
Imp-PER's and are skipped.

The data are real CartPole transitions from a random policy, tiled to ``N`` items. Usage::

    python scripts/benchmarks/bench_sampler.py [--quick] [--out results/bench_sampler/bench_sampler.json]
    python scripts/benchmarks/bench_sampler.py --rank --out results/bench_sampler/bench_rank_sampler.json
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import shlex
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from itertools import cycle
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.envs import GymEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_impper import ImpPERLoss, make_replay_buffer, make_schedule, sweep_td_error
from torchrl_impper.analysis import environment

SAMPLERS = ("per", "impper")
RANK_SAMPLERS = ("per", "per_rank", "impper_rank")  # --rank
LEVELS = ("sampler", "buffer")  # the sample + update levels the sampler-ratio target applies to
SPLIT_LEVELS = ("sample", "update_priority")  # the sampler level's two calls, timed alone
INDEX_POOL = 64  # index batches each sampler draws beforehand for timing update_priority alone
NEVER = 10**15  # a refit/predict period that no benchmark reaches
SAMPLER_RATIO_TARGET = 1.05
RANK_RATIO_TARGET = 1.2  # issue #36: rank-based sample + update against the proportional sampler
SWEEP_RATIO_TARGET = 1.25
# "Independent of N": the per-step cost at the largest memory is within this factor of the cost at
# the smallest one (median of per-round ratios). Repeated runs on a shared machine move by ~10-20%.
SCHEDULE_SPREAD_TARGET = 1.2

Timings = dict[str, list[float]]


@dataclass(frozen=True)
class Settings:
    sizes: tuple[int, ...]
    rounds: int  # rounds of the sample/update and schedule measurements
    calls: int  # sample/update calls per timed block
    schedule_calls: int  # schedule steps per timed block
    sweep_rounds: int  # rounds of the sweep measurement
    batch_sizes: tuple[int, ...] = (32, 256)
    sweep_batch_size: int = 1024
    sweep_block_items: int = 200_000  # a sweep block repeats small memories up to this many items
    real_transitions: int = 4096


FULL = Settings(
    sizes=(10_000, 100_000, 1_000_000), rounds=31, calls=300, schedule_calls=2000, sweep_rounds=11
)
QUICK = Settings(sizes=(10_000, 100_000), rounds=7, calls=100, schedule_calls=1000, sweep_rounds=3)


# --------------------------------------------------------------------------------------- timing
def time_block(fn: Callable[[], object], calls: int) -> float:
    """Mean microseconds per call over ``calls`` back-to-back calls, with the garbage collector off."""
    gc_enabled = gc.isenabled()
    gc.disable()
    try:
        start = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        return (time.perf_counter_ns() - start) / calls / 1e3
    finally:
        if gc_enabled:
            gc.enable()


def interleave(
    groups: dict[str, dict[str, Callable[[], object]]], rounds: int, calls: int
) -> dict[str, Timings]:
    """Per-round microseconds per call of every candidate of every group.

    Each round times every group once, its candidates back to back in an order that rotates from
    round to round; one untimed block of each candidate warms up first.
    """
    for candidates in groups.values():
        for fn in candidates.values():
            time_block(fn, max(1, calls // 10))
    timings = {group: {name: [] for name in candidates} for group, candidates in groups.items()}
    for round_index in range(rounds):
        for group, candidates in groups.items():
            names = list(candidates)
            shift = round_index % len(names)
            for name in names[shift:] + names[:shift]:
                timings[group][name].append(time_block(candidates[name], calls))
    return timings


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def median_ratio(numerator: list[float], denominator: list[float]) -> float:
    return median([a / b for a, b in zip(numerator, denominator, strict=True)])


def summarize(timings: Timings) -> dict[str, object]:
    return {
        **{f"{name}_us": median(values) for name, values in timings.items()},
        "rounds_us": {name: [round(v, 3) for v in values] for name, values in timings.items()},
    }


# ------------------------------------------------------------------------------------ workload
def cartpole_transitions(count: int, env: GymEnv) -> TensorDictBase:
    """``count`` real CartPole transitions under a random policy, flattened to 1-D."""
    env.set_seed(0)
    torch.manual_seed(0)
    return env.rollout(count, break_when_any_done=False).reshape(-1)


def cartpole_dqn_loss(env: GymEnv) -> tuple[ImpPERLoss, nn.Module]:
    """The test suite's CartPole double-DQN loss (tests/pipelines.py), and its value MLP."""
    torch.manual_seed(0)
    mlp = MLP(in_features=4, out_features=2, num_cells=[32])
    actor = QValueActor(mlp, in_keys=["observation"], spec=env.action_spec)
    dqn = DQNLoss(actor, delay_value=True, double_dqn=True, action_space=env.action_spec)
    dqn.make_value_estimator(gamma=0.99)
    return ImpPERLoss(dqn), mlp


def filled_buffers(
    transitions: TensorDictBase, size: int, samplers: tuple[str, ...]
) -> dict[str, TensorDictReplayBuffer]:
    """A buffer of each scheme in ``samplers`` with ``size`` items, identical data and stored
    priorities.

    Each sampler draws from its own generator with the same seed, so PER and Imp-PER draw the same
    indices while they see the same priority updates.
    """
    data = transitions[torch.arange(size) % len(transitions)]
    priorities = torch.rand(size, generator=torch.Generator().manual_seed(1))
    buffers = {}
    for scheme in samplers:
        generator = torch.Generator().manual_seed(0)
        if samplers == RANK_SAMPLERS and scheme == "per":  # what a TorchRL user runs: TorchRL alone
            rb = TensorDictReplayBuffer(
                storage=LazyTensorStorage(size),
                sampler=PrioritizedSampler(size, alpha=0.6, beta=0.4, eps=1e-6),
                batch_size=32,
                generator=generator,
            )
        else:
            rb = make_replay_buffer(scheme, size, batch_size=32, generator=generator)
        rb.extend(data)
        rb.update_priority(torch.arange(size), priorities)
        if scheme == "impper_rank":  # the sketch of a sweep, as after the schedule's first step
            rb.sampler.refit(torch.rand(size, generator=torch.Generator().manual_seed(3)))
        if scheme in RANK_SAMPLERS[1:]:  # no re-sort inside the timed blocks: bench_resort adds its share
            rb.sampler.resort_after = NEVER
        buffers[scheme] = rb
    return buffers


def sampler_step(rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor) -> Callable[[], None]:
    sampler, storage = rb.sampler, rb.storage

    def step() -> None:
        index, _ = sampler.sample(storage, batch_size)
        sampler.update_priority(index, priority)

    return step


def buffer_step(rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor) -> Callable[[], None]:
    def step() -> None:
        batch = rb.sample(batch_size)
        batch["td_error"] = priority
        rb.update_tensordict_priority(batch)

    return step


def sample_only_step(
    rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor
) -> Callable[[], None]:
    sampler, storage = rb.sampler, rb.storage

    def step() -> None:
        sampler.sample(storage, batch_size)

    return step


def update_only_step(
    rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor
) -> Callable[[], None]:
    """``update_priority`` on ``INDEX_POOL`` index batches the sampler draws now, used in turn.

    Both samplers draw the same pool (same generator state), so their trees stay identical.
    """
    sampler, storage = rb.sampler, rb.storage
    pool = cycle([sampler.sample(storage, batch_size)[0] for _ in range(INDEX_POOL)])

    def step() -> None:
        sampler.update_priority(next(pool), priority)

    return step


STEPS = {
    "sampler": sampler_step,
    "buffer": buffer_step,
    "sample": sample_only_step,
    "update_priority": update_only_step,
}


# ---------------------------------------------------------------------------------- benchmarks
def bench_sample_update(
    buffers: dict[int, dict[str, TensorDictReplayBuffer]], settings: Settings, samplers: tuple[str, ...]
) -> dict[str, list[dict[str, object]]]:
    """Rows of ``sample_update`` (levels ``LEVELS``) and ``sampler_split`` (``SPLIT_LEVELS``),
    all timed in the same rounds."""
    groups, keys = {}, {}
    for size, pair in buffers.items():
        for batch_size in settings.batch_sizes:
            priority = torch.rand(batch_size, generator=torch.Generator().manual_seed(2))
            for level in (*LEVELS, *SPLIT_LEVELS):
                name = f"{level} N={size} B={batch_size}"
                groups[name] = {
                    scheme: STEPS[level](pair[scheme], batch_size, priority) for scheme in samplers
                }
                keys[name] = {"level": level, "N": size, "B": batch_size}
    timings = interleave(groups, settings.rounds, settings.calls)
    rows = [
        {
            **keys[name],
            **summarize(times),
            **{
                f"ratio_{scheme}_over_per": median_ratio(times[scheme], times["per"])
                for scheme in samplers
                if scheme != "per"
            },
        }
        for name, times in timings.items()
    ]
    by_level = {level: [row for row in rows if row["level"] == level] for level in (*LEVELS, *SPLIT_LEVELS)}
    return {
        "sample_update": [row for level in LEVELS for row in by_level[level]],
        "sampler_split": [row for level in SPLIT_LEVELS for row in by_level[level]],
    }


def bench_sweep(
    rb: TensorDictReplayBuffer, loss: ImpPERLoss, mlp: nn.Module, settings: Settings
) -> dict[str, object]:
    storage, sampler, chunk = rb.storage, rb.sampler, settings.sweep_batch_size
    starts = range(0, len(storage), chunk)
    slices = [storage.get(slice(start, start + chunk)) for start in starts]
    observations = [piece["observation"] for piece in slices]
    fresh = sweep_td_error(rb, loss.td_error, batch_size=chunk)
    calls = max(1, round(settings.sweep_block_items / len(storage)))

    def sweep_refit() -> None:
        sampler.refit(sweep_td_error(rb, loss.td_error, batch_size=chunk))

    @torch.no_grad()
    def bare_forward() -> None:
        for piece in slices:
            loss.loss_module(piece)

    @torch.no_grad()
    def value_net_forward() -> None:
        for obs in observations:
            mlp(obs)

    def storage_slicing() -> None:
        for start in starts:
            storage.get(slice(start, start + chunk))

    candidates = {
        "sweep_refit": sweep_refit,
        "refit": lambda: sampler.refit(fresh),
        "storage_slicing": storage_slicing,
        "bare_forward": bare_forward,
        "value_net_forward": value_net_forward,
    }
    times = interleave({"sweep": candidates}, settings.sweep_rounds, calls)["sweep"]
    return {
        "N": len(storage),
        "chunk": chunk,
        "calls_per_block": calls,
        **summarize(times),
        "ratio_sweep_refit_over_bare": median_ratio(times["sweep_refit"], times["bare_forward"]),
        "ratio_refit_over_bare": median_ratio(times["refit"], times["bare_forward"]),
        "ratio_slicing_over_bare": median_ratio(times["storage_slicing"], times["bare_forward"]),
        "ratio_sweep_refit_over_value_net": median_ratio(times["sweep_refit"], times["value_net_forward"]),
    }


def bench_schedule_steps(
    buffers: dict[int, TensorDictReplayBuffer], loss: ImpPERLoss, settings: Settings
) -> list[dict[str, object]]:
    """Non-sweep schedule steps; the samplers must already be fitted (``bench_sweep`` refits them).

    The schedules resume after their first step (the sweep) through their state dict.
    """
    candidates = {}
    for size, rb in buffers.items():
        for step_kind, predict_every in (("count", NEVER), ("predict", 1)):
            schedule = make_schedule(
                "impper", rb, loss.td_error, refit_every=NEVER, predict_every=predict_every
            )
            schedule.load_state_dict({"steps": 1})
            candidates[f"{step_kind} N={size}"] = schedule.step
    times = interleave({"schedule": candidates}, settings.rounds, settings.schedule_calls)["schedule"]
    smallest = min(buffers)
    results = []
    for size in buffers:
        row = {"N": size}
        for step_kind in ("count", "predict"):
            mine, base = times[f"{step_kind} N={size}"], times[f"{step_kind} N={smallest}"]
            row[f"{step_kind}_us"] = median(mine)
            row[f"{step_kind}_rounds_us"] = [round(v, 4) for v in mine]
            row[f"{step_kind}_ratio_to_smallest_N"] = median_ratio(mine, base)
        results.append(row)
    return results


def bench_resort(
    buffers: dict[int, dict[str, TensorDictReplayBuffer]], settings: Settings, sample_update: list[dict]
) -> list[dict[str, object]]:
    """Per N: one ``resort()`` of each rank sampler (median over rounds), and per B the
    sampler-level time with its share of re-sorts (``B / N`` per step at ``resort_after=1``)
    against PER's."""
    rows = []
    for size, group in buffers.items():
        schemes = [scheme for scheme in group if scheme != "per"]
        timings = interleave(
            {"resort": {scheme: group[scheme].sampler.resort for scheme in schemes}},
            max(3, settings.sweep_rounds),
            1,
        )["resort"]
        for batch_size in settings.batch_sizes:
            measured = next(
                r for r in sample_update if (r["level"], r["N"], r["B"]) == ("sampler", size, batch_size)
            )
            row = {"N": size, "B": batch_size, "per_us": measured["per_us"]}
            for scheme in schemes:
                resort_us = median(timings[scheme])
                share = resort_us * batch_size / size
                row[f"{scheme}_resort_ms"] = resort_us / 1e3
                row[f"{scheme}_amortised_us"] = measured[f"{scheme}_us"] + share
                row[f"ratio_{scheme}_amortised_over_per"] = row[f"{scheme}_amortised_us"] / measured["per_us"]
            rows.append(row)
    return rows


# ------------------------------------------------------------------------------------- report
def targets(results: dict[str, object]) -> dict[str, dict[str, object]]:
    """The worst measured value of each target's quantity, its limit, and whether it was met."""
    rows = results["sample_update"]
    if "ratio_impper_over_per" not in rows[0]:  # --rank
        worst = {
            f"{scheme}_ratio": max(
                *(row[f"ratio_{scheme}_over_per"] for row in rows),
                *(row[f"ratio_{scheme}_amortised_over_per"] for row in results["resort"]),
            )
            for scheme in RANK_SAMPLERS[1:]
        }
        limits = dict.fromkeys(worst, RANK_RATIO_TARGET)
    else:
        worst = {
            "sampler_ratio": max(row["ratio_impper_over_per"] for row in rows),
            "schedule_spread": max(
                max(row["count_ratio_to_smallest_N"], row["predict_ratio_to_smallest_N"])
                for row in results["schedule_step"]
            ),
            "sweep_ratio": max(row["ratio_sweep_refit_over_bare"] for row in results["sweep"]),
        }
        limits = {
            "sampler_ratio": SAMPLER_RATIO_TARGET,
            "schedule_spread": SCHEDULE_SPREAD_TARGET,
            "sweep_ratio": SWEEP_RATIO_TARGET,
        }
    return {
        name: {"target": limits[name], "worst": value, "met": bool(value <= limits[name])}
        for name, value in worst.items()
    }


def ratio_table(rows: list[dict[str, object]], label: str, schemes: list[str]) -> list[str]:
    """One row per (level, N, B): each candidate's median time and its ratio to PER's."""
    others = [scheme for scheme in schemes if scheme != "per"]
    head = [f"{scheme} (µs)" for scheme in schemes] + [f"{scheme} / per" for scheme in others]
    lines = [f"| {label} | N | B | " + " | ".join(head) + " |", "|---|---:|---:|" + "---:|" * len(head)]
    for row in rows:
        cells = [f"{row[f'{scheme}_us']:.1f}" for scheme in schemes]
        cells += [f"{row[f'ratio_{scheme}_over_per']:.3f}" for scheme in others]
        lines.append(f"| {row['level']} | {row['N']:.0e} | {row['B']} | " + " | ".join(cells) + " |")
    return lines


def markdown_tables(results: dict[str, object]) -> str:
    schemes = list(results["sample_update"][0]["rounds_us"])
    lines = ratio_table(results["sample_update"], "level", schemes)
    lines += ["", *ratio_table(results["sampler_split"], "call", schemes)]
    if "schedule_step" not in results:  # --rank
        others = [scheme for scheme in schemes if scheme != "per"]
        head = [f"{scheme}: re-sort (ms), sampler level with its share (µs), / per" for scheme in others]
        lines += [
            "",
            "| N | B | per (µs) | " + " | ".join(head) + " |",
            "|---:|---:|---:|" + "---|" * len(head),
        ]
        for row in results["resort"]:
            cells = [
                f"{row[f'{k}_resort_ms']:.1f}, {row[f'{k}_amortised_us']:.1f}, "
                f"{row[f'ratio_{k}_amortised_over_per']:.3f}"
                for k in others
            ]
            lines.append(f"| {row['N']:.0e} | {row['B']} | {row['per_us']:.1f} | " + " | ".join(cells) + " |")
        return "\n".join(lines)
    lines += [
        "",
        "| N | count step (µs) | vs smallest N | predict step (µs) | vs smallest N |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in results["schedule_step"]:
        lines.append(
            f"| {row['N']:.0e} | {row['count_us']:.2f} | {row['count_ratio_to_smallest_N']:.3f} "
            f"| {row['predict_us']:.2f} | {row['predict_ratio_to_smallest_N']:.3f} |"
        )
    lines += [
        "",
        "| N | sweep + refit (ms) | refit (ms) | storage slicing (ms) | bare loss forward (ms) "
        "| value-net forward (ms) | sweep+refit / bare | refit / bare | slicing / bare |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in results["sweep"]:
        lines.append(
            f"| {row['N']:.0e} | {row['sweep_refit_us'] / 1e3:.1f} | {row['refit_us'] / 1e3:.2f} "
            f"| {row['storage_slicing_us'] / 1e3:.2f} | {row['bare_forward_us'] / 1e3:.1f} "
            f"| {row['value_net_forward_us'] / 1e3:.1f} | {row['ratio_sweep_refit_over_bare']:.3f} "
            f"| {row['ratio_refit_over_bare']:.3f} | {row['ratio_slicing_over_bare']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N up to 1e5 and few rounds (about a minute)")
    parser.add_argument("--out", type=Path, default=Path("results/bench_sampler/bench_sampler.json"))
    parser.add_argument("--rank", action="store_true", help="rank-based PER against PER (issue #36)")
    args = parser.parse_args()
    samplers = RANK_SAMPLERS if args.rank else SAMPLERS
    settings = QUICK if args.quick else FULL

    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore", message="No target network updater")
    warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")  # rb.sample(B) is intended

    report = {
        "environment": environment(),
        "torch_threads": torch.get_num_threads(),
        "command": shlex.join(["python", *sys.argv]),
        "mode": ("quick" if args.quick else "full") + (" rank" if args.rank else ""),
        "settings": asdict(settings),
    }
    started = time.perf_counter()
    env = GymEnv("CartPole-v1")
    transitions = cartpole_transitions(settings.real_transitions, env)
    loss, mlp = cartpole_dqn_loss(env)
    buffers = {size: filled_buffers(transitions, size, samplers) for size in settings.sizes}
    results: dict[str, object] = dict(bench_sample_update(buffers, settings, samplers))
    if args.rank:
        results["resort"] = bench_resort(buffers, settings, results["sample_update"])
    else:
        impper = {size: pair["impper"] for size, pair in buffers.items()}
        results["sweep"] = [bench_sweep(rb, loss, mlp, settings) for rb in impper.values()]
        results["schedule_step"] = bench_schedule_steps(impper, loss, settings)
    results["targets"] = targets(results)

    report["load_average_at_end"] = os.getloadavg()
    report.update(wall_s=round(time.perf_counter() - started, 1), **results)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(markdown_tables(results))
    print(json.dumps(results["targets"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
