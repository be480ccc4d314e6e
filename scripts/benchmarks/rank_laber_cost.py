"""What rank-based LaBER costs a training update (issue #49, docs/results.md section 9h).

For each scheme (default ``per_rank``, ``laber_rank``, ``laber_rank_nowrite``), the default
CartPole DQN trainer (``impper-train``'s config, compiled as by default) is built with
``replay.capacity=N`` and its memory filled with ``N`` items: 1,000 real transitions from the
first trainer's own collector, written ``N / 1,000`` times (the cost of a draw does not depend on
what the items hold), then stored errors drawn at random (one seed, the same for every scheme) and
a re-sort. What is timed is one ``Run.train_step``: the schedule, the draw (with ``laber_rank``'s
forward pass of ``m B`` candidates and their priority write), the loss, backward, Adam, the target
update and the priority update. ``laber_rank_nowrite`` is ``laber_rank`` with
``replay.sampler.write_candidates=false``.

Each round times a block of ``--calls`` back-to-back steps of every scheme, in an order that
rotates (``bench_sampler.interleave``, one untimed block first, after ``--warmup`` steps that
compile); the report is the median over rounds of each scheme's microseconds per step and of its
per-round ratio to ``per_rank``. One torch thread; the load average is recorded before and after.
Usage::

    python scripts/benchmarks/rank_laber_cost.py --out results/bench_sampler/rank_laber_cost.json
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
from pathlib import Path

import torch

from torchrl_impper.analysis import environment
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampler import interleave, median, median_ratio  # noqa: E402  (the sibling benchmark's timer)

ROOT = Path(__file__).resolve().parents[2]
SCHEMES = {
    "per_rank": ["replay=per_rank"],
    "laber_rank": ["replay=laber_rank"],
    "laber_rank_nowrite": ["replay=laber_rank", "replay.sampler.write_candidates=false"],
}
COLLECTED = 1_000  # real transitions, written capacity / COLLECTED times


def collected(run: Run, frames: int):
    """``frames`` transitions from ``run``'s collector (its random warm-up policy), one tensordict."""
    batches, count = [], 0
    for data in run.collector:
        batches.append(data.reshape(-1).clone())
        count += data.numel()
        if count >= frames:
            break
    return torch.cat(batches)[:frames]


def filled(run: Run, data, capacity: int, errors: torch.Tensor) -> None:
    for _ in range(capacity // len(data)):
        run.replay.extend(data)
    run.replay.update_priority(torch.arange(capacity), errors)
    run.replay.sampler.resort()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=list(SCHEMES))
    parser.add_argument("--capacity", type=int, default=100_000, help="N, a multiple of 1,000")
    parser.add_argument("--rounds", type=int, default=11)
    parser.add_argument("--calls", type=int, default=200, help="steps per timed block")
    parser.add_argument("--warmup", type=int, default=50, help="untimed steps first (the compile)")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides, for every scheme")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "bench_sampler" / "rank_laber_cost.json"
    )
    args = parser.parse_args()
    if args.capacity % COLLECTED:
        parser.error(f"--capacity must be a multiple of {COLLECTED}, got {args.capacity}")
    torch.set_num_threads(1)
    errors = torch.rand(args.capacity, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(),
        "settings": {k: v for k, v in vars(args).items() if k != "out"} | {"torch_threads": 1},
        "load_average_start": list(os.getloadavg()),
    }
    runs, data = {}, None
    with tempfile.TemporaryDirectory() as root:
        try:
            for scheme in args.schemes:
                overrides = [*SCHEMES[scheme], f"replay.capacity={args.capacity}", *args.extra]
                run = runs[scheme] = Run(compose_job(overrides), Path(root) / scheme)
                data = collected(run, COLLECTED) if data is None else data
                filled(run, data, args.capacity, errors)
                for _ in range(args.warmup):
                    run.train_step()
            timings = interleave(
                {"step": {s: r.train_step for s, r in runs.items()}}, args.rounds, args.calls
            )
        finally:
            for run in runs.values():
                run.close()
    step = timings["step"]
    base = args.schemes[0]
    results["rows"] = [
        {
            "scheme": scheme,
            "overrides": SCHEMES[scheme],
            "step_us": median(step[scheme]),
            f"ratio_to_{base}": median_ratio(step[scheme], step[base]),
            "rounds_us": [round(v, 3) for v in step[scheme]],
        }
        for scheme in args.schemes
    ]
    results["load_average_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print(f"| scheme | step (µs) | / {base} |")
    print("|---|---:|---:|")
    for row in results["rows"]:
        print(f"| {row['scheme']} | {row['step_us']:.0f} | {row[f'ratio_to_{base}']:.2f} |")
    print(f"load average: start {results['load_average_start']}, end {results['load_average_end']}")


if __name__ == "__main__":
    main()
