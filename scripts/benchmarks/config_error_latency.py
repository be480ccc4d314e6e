"""Seconds from ``impper-train`` with a config error to its one-line refusal (issue #46: "a config
error takes 6-18 s to appear").

Each refused command line runs ``--runs`` times in a fresh process, ``python -m
torchrl_impper.train ARGS``, timed from the start to the exit (the wall clock, and the process's
user + system CPU seconds). With ``--baseline-src DIR`` (a checkout of an earlier commit, e.g. made
by ``git worktree add``) each run is paired with the same command run with ``PYTHONPATH=DIR``, the
two taken in turn so that a drift in the machine's speed moves both; the ratio is taken pair by
pair. Medians are reported. Every run must fail (a config error exits 1) and print the line it is
expected to: a command line that starts a run is an error of this script.

    python scripts/benchmarks/config_error_latency.py                         # this checkout, 5 runs
    git worktree add --detach /tmp/old f6e801f
    python scripts/benchmarks/config_error_latency.py --baseline-src /tmp/old --runs 5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from torchrl_impper.analysis import environment

ROOT = Path(__file__).resolve().parents[2]
# command line -> a part of the line it must be refused with (the cases)
REFUSED = {
    "+collector.total_frame=3000": "collector.total_frame",
    "collector.total_frame=3000": "collector.total_frame",
    "replay=perr": "perr",
    "seed=abc": "abc",
    "algo.gamma=2": "gamma",
    "replay.alpha=-1": "alpha",  # a component's own check: needs its constructor, so TorchRL
}


def refusal_seconds(args: str, src: Path | None) -> dict[str, float]:
    """Wall and CPU seconds of one refused ``impper-train ARGS`` (``src`` first on the path)."""
    env = dict(os.environ, PYTHONPATH=str(src)) if src else dict(os.environ)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as cwd:  # where a run that did start would write
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "torchrl_impper.train", *shlex.split(args)],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
            timeout=300,
            check=False,
        )
        wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode == 0 or REFUSED[args] not in proc.stderr:
        raise RuntimeError(f"{args!r} was not refused (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


def measure(args: str, runs: int, baseline: Path | None) -> dict[str, object]:
    """``runs`` timings of ``args`` (and of the baseline, in turn), with their medians."""
    ours, theirs = [], []
    for _ in range(runs):
        ours.append(refusal_seconds(args, None))
        if baseline:
            theirs.append(refusal_seconds(args, baseline))
    row: dict[str, object] = {
        "runs": ours,
        "median_wall_s": statistics.median(r["wall_s"] for r in ours),
        "median_cpu_s": statistics.median(r["cpu_s"] for r in ours),
    }
    if baseline:
        row["baseline_runs"] = theirs
        row["baseline_median_wall_s"] = statistics.median(r["wall_s"] for r in theirs)
        row["median_wall_ratio"] = statistics.median(
            a["wall_s"] / b["wall_s"] for a, b in zip(ours, theirs, strict=True)
        )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--baseline-src", type=Path, help="an earlier checkout, run with PYTHONPATH=DIR")
    parser.add_argument("--cases", nargs="+", default=list(REFUSED), choices=list(REFUSED))
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "config_error_latency" / "config_error_latency.json"
    )
    args = parser.parse_args()
    if args.runs < 1:
        parser.error(f"--runs must be at least 1, got {args.runs}")
    if args.baseline_src and not (args.baseline_src / "torchrl_impper" / "train.py").is_file():
        parser.error(f"--baseline-src {args.baseline_src} holds no torchrl_impper/train.py: name a checkout")
    machine = environment()
    baseline_commit = None
    if args.baseline_src:
        commit = ["git", "-C", str(args.baseline_src), "rev-parse", "HEAD"]
        baseline_commit = subprocess.run(commit, capture_output=True, text=True, check=True).stdout.strip()
    cases = {case: measure(case, args.runs, args.baseline_src) for case in args.cases}
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": machine,
        "baseline_commit": baseline_commit,
        "cases": cases,
        "load_average_after": os.getloadavg(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    for case, row in cases.items():
        line = f"impper-train {case}: {row['median_wall_s']:.2f} s wall, {row['median_cpu_s']:.2f} s CPU"
        if args.baseline_src:
            line += f" (baseline {row['baseline_median_wall_s']:.2f} s, ratio {row['median_wall_ratio']:.3f})"
        print(line)


if __name__ == "__main__":
    main()
