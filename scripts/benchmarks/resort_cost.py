"""What a re-sort at every update costs rank-based PER (issue #49, docs/results.md section 9f).

Per memory size ``N`` and batch ``B``, one training step's replay traffic at the sampler level
(``sampler.sample(storage, B)`` then ``sampler.update_priority(index, priority)`` with ``B`` fixed
random errors), for two ``per_rank`` buffers (``make_replay_buffer("per_rank")``) holding the same
``N`` items and stored errors, drawing with the same seed:

* ``lazy``: the default sampler with its re-sort held off (``resort_after`` past reach), the
  per-step cost section 9b measured;
* ``exact``: ``resort_after=1e-9``, which re-sorts after every update (a step writes ``B >= 1``
  priorities, and a re-sort runs once the writes since the last one reach ``resort_after`` x N);
  the script counts the re-sorts in its warm-up and refuses to time it otherwise;

and ``resort``: one ``resort()`` of the lazy sampler alone. ``exact - lazy`` is what the re-sort
adds per update; ``lazy + resort x B / N`` is the default's amortised cost (one re-sort per N
writes), as in section 9b.

Everything runs in one process with ``torch.set_num_threads(1)``; each measurement is a block of
back-to-back calls with the garbage collector off (``bench_sampler.time_block``), the candidates
of one (N, B) alternate within each round (their order rotates), all sizes and batches are timed
in every round, and the reports are medians over rounds (and medians of the per-round
differences and ratios). The load average is recorded at every round: on a shared machine the
times are under load. Usage::

    python scripts/benchmarks/resort_cost.py --out results/bench_sampler/resort_cost.json
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import sys
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_impper import make_replay_buffer
from torchrl_impper.analysis import environment

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampler import time_block  # noqa: E402  (the sibling benchmark's timer)

ROOT = Path(__file__).resolve().parents[2]
EXACT = 1e-9  # re-sorts after every update for N up to 1e9 (scripts/studies/cliffwalk_study.py)
NEVER = 1e15  # a resort_after no benchmark reaches


def buffer(size: int, errors: torch.Tensor, resort_after: float):
    rb = make_replay_buffer("per_rank", size, batch_size=32, generator=torch.Generator().manual_seed(0))
    rb.extend(TensorDict(observation=torch.arange(size, dtype=torch.float32)[:, None], batch_size=[size]))
    rb.update_priority(torch.arange(size), errors)
    rb.sampler.resort()
    rb.sampler.resort_after = resort_after
    return rb


def step(rb, batch_size: int, priority: torch.Tensor):
    sampler, storage = rb.sampler, rb.storage

    def run() -> None:
        index, _ = sampler.sample(storage, batch_size)
        sampler.update_priority(index, priority)

    return run


def resorts_per_step(rb, batch_size: int, priority: torch.Tensor, steps: int = 5) -> float:
    """Re-sorts per update over ``steps`` updates, counted by wrapping ``resort``."""
    sampler, count = rb.sampler, []
    original = sampler.resort
    sampler.resort = lambda: (count.append(1), original())
    try:
        run = step(rb, batch_size, priority)
        for _ in range(steps):
            run()
    finally:
        del sampler.resort
    return len(count) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[8, 32, 256])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--lazy-calls", type=int, default=300)
    parser.add_argument(
        "--exact-budget", type=float, default=3e6, help="exact calls a block: budget / N, at least 5"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench_sampler" / "resort_cost.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(),
        "settings": {
            **{k: v for k, v in vars(args).items() if k != "out"},
            "torch_threads": 1,
            "exact": EXACT,
        },
    }
    candidates = {}  # (N, B) -> {"lazy": (fn, calls), "exact": (fn, calls)}
    resorts = {}  # N -> (fn, calls)
    checks = {}
    for size in args.sizes:
        errors = torch.rand(size, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
        lazy, exact = buffer(size, errors, NEVER), buffer(size, errors, EXACT)
        exact_calls = max(5, int(args.exact_budget / size))
        for batch_size in args.batch_sizes:
            priority = torch.rand(batch_size, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
            checks[f"{size}:{batch_size}"] = {
                "lazy_resorts_per_update": resorts_per_step(lazy, batch_size, priority),
                "exact_resorts_per_update": resorts_per_step(exact, batch_size, priority),
            }
            if checks[f"{size}:{batch_size}"] != {
                "lazy_resorts_per_update": 0.0,
                "exact_resorts_per_update": 1.0,
            }:
                raise RuntimeError(f"N={size} B={batch_size}: {checks[f'{size}:{batch_size}']}")
            candidates[size, batch_size] = {
                "lazy": (step(lazy, batch_size, priority), args.lazy_calls),
                "exact": (step(exact, batch_size, priority), exact_calls),
            }
        resorts[size] = (lazy.sampler.resort, exact_calls)
    results["resort_checks"] = checks
    for group in candidates.values():  # warm-up, untimed
        for fn, calls in group.values():
            time_block(fn, max(1, calls // 10))
    timings = {key: {"lazy": [], "exact": []} for key in candidates}
    resort_us = {size: [] for size in resorts}
    load = []
    for round_index in range(args.rounds):
        load.append(list(os.getloadavg()))
        for key, group in candidates.items():
            names = ["lazy", "exact"][round_index % 2 :] + ["lazy", "exact"][: round_index % 2]
            for name in names:
                fn, calls = group[name]
                timings[key][name].append(time_block(fn, calls))
        for size, (fn, calls) in resorts.items():
            resort_us[size].append(time_block(fn, calls))
    load.append(list(os.getloadavg()))
    rows = []
    for (size, batch_size), times in timings.items():
        lazy, exact = times["lazy"], times["exact"]
        resort = statistics.median(resort_us[size])
        lazy_us = statistics.median(lazy)
        rows.append(
            {
                "N": size,
                "B": batch_size,
                "lazy_us": lazy_us,
                "exact_us": statistics.median(exact),
                "added_us": statistics.median([e - lz for e, lz in zip(exact, lazy, strict=True)]),
                "ratio_exact_over_lazy": statistics.median(
                    [e / lz for e, lz in zip(exact, lazy, strict=True)]
                ),
                "resort_us": resort,
                "lazy_amortised_us": lazy_us + resort * batch_size / size,
                "rounds_us": {"lazy": [round(v, 3) for v in lazy], "exact": [round(v, 3) for v in exact]},
            }
        )
    results["rows"] = rows
    results["resort_rounds_us"] = {str(k): [round(v, 3) for v in v_] for k, v_ in resort_us.items()}
    results["load_average_per_round"] = load
    results["environment_end"] = {"load_average": list(os.getloadavg())}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print("| N | B | lazy (µs) | exact (µs) | added (µs) | exact / lazy | resort() (ms) |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['N']:.0e} | {r['B']} | {r['lazy_us']:.0f} | {r['exact_us']:.0f} | {r['added_us']:.0f} | "
            f"{r['ratio_exact_over_lazy']:.1f} | {r['resort_us'] / 1e3:.2f} |"
        )
    print(f"load average per round: first {load[0]}, last {load[-1]}")


if __name__ == "__main__":
    main()
