"""Time to solve CartPole-v1 with the default config, for Imp-PER and PER, several seeds.

Runs ``impper-train replay=<kind> seed=<s>`` (the README's main command, default config: stop at a
greedy return of 475) one run at a time, and records per run: wall-clock seconds, frames at stop,
whether it solved, the final greedy return and the mean per-call timings the trainer logged
(sample / priority update / learner / sum model / collect). A run whose result is already in the
results file is not redone. Writes ``docs/results/cartpole_solve.json``.

    python scripts/cartpole_solve.py --seeds 0 1 2 3 4 --replays impper per
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMINGS = ("sample", "priority_update", "learner", "sum_model", "collect")


def read_metric(run_dir: Path, name: str) -> list[tuple[int, float]]:
    path = run_dir / "logs" / "metrics" / "scalars" / f"{name}.csv"
    if not path.exists():
        return []
    return [(int(f), float(v)) for f, v in (line.split(",") for line in path.read_text().split())]


def one_run(replay: str, seed: int, runs_dir: Path) -> dict:
    run_dir = runs_dir / f"{replay}_s{seed}"
    command = [
        sys.executable,
        "-m",
        "torchrl_impper.train",
        f"replay={replay}",
        f"seed={seed}",
        "progress=false",
        f"hydra.run.dir={run_dir}",
    ]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode:
        raise RuntimeError(f"{' '.join(command)} failed:\n{proc.stderr[-3000:]}")
    returns = read_metric(run_dir, "eval/return")
    return {
        "replay": replay,
        "seed": seed,
        "wall_seconds": seconds,
        "frames": returns[-1][0],
        "solved": "solved:" in proc.stdout,
        "final_eval_return": returns[-1][1],
        "eval_returns": returns,
        "seconds_per_call": {
            part: statistics.median(v for _, v in read_metric(run_dir, f"time/{part}")) for part in TIMINGS
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--replays", nargs="+", default=["impper", "per"])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "cartpole_solve.json")
    parser.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "cartpole_solve")
    args = parser.parse_args()
    import torch
    import torchrl

    results = json.loads(args.out.read_text()) if args.out.exists() else {"runs": []}
    done = {(r["replay"], r["seed"]) for r in results["runs"]}
    results["machine"] = {
        "platform": platform.platform(),
        "processor": platform.processor(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
    }
    results["command"] = " ".join(["python", *sys.argv])
    for seed in args.seeds:
        for replay in args.replays:
            if (replay, seed) in done:
                continue
            results["runs"].append(one_run(replay, seed, args.runs_dir))
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(results, indent=1))
            run = results["runs"][-1]
            print(
                f"{replay} seed {seed}: solved={run['solved']} frames={run['frames']} "
                f"{run['wall_seconds']:.0f}s final={run['final_eval_return']:.1f}",
                flush=True,
            )
    for replay in args.replays:
        runs = [r for r in results["runs"] if r["replay"] == replay]
        if runs:
            print(
                f"{replay}: solved {sum(r['solved'] for r in runs)}/{len(runs)}, median "
                f"{statistics.median(r['wall_seconds'] for r in runs):.0f}s, median frames "
                f"{statistics.median(r['frames'] for r in runs):.0f}"
            )


if __name__ == "__main__":
    main()
