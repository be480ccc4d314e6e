"""Time to solve CartPole-v1 with the default config, for Imp-PER and PER, several seeds.

Runs ``impper-train replay=<scheme> seed=<s>`` (the README's main command, default config: stop at a
greedy return of 475) one run at a time, and records per run: wall-clock seconds, frames at stop,
whether it solved, the final greedy return and the mean per-call timings the trainer logged
(sample / priority update / learner / sum model / collect). A run whose result is already in the
results file is not redone. Writes ``results/cartpole_solve/cartpole_solve.json``.

    python scripts/studies/cartpole_solve.py --seeds 0 1 2 3 4 --replays impper per
    python scripts/studies/cartpole_solve.py --replays impper --overrides compile.compile=true \\
        --out results/cartpole_solve/cartpole_solve_compiled.json --runs-dir runs/cartpole_solve_compiled

A run records its ``overrides``; the file's runs are those of one set of overrides (one ``--out``
per set).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.runs import read_scalars, train_in_subprocess

ROOT = Path(__file__).resolve().parents[2]
TIMINGS = ("sample", "priority_update", "learner", "sum_model", "collect")


def one_run(replay: str, seed: int, runs_dir: Path, overrides: list[str]) -> dict:
    run_dir = runs_dir / f"{replay}_s{seed}"
    proc, seconds = train_in_subprocess(
        [f"replay={replay}", f"seed={seed}", "progress=false", *overrides], run_dir
    )
    if proc.returncode:
        raise RuntimeError(f"{' '.join(proc.args)} failed:\n{proc.stderr[-3000:]}")
    scalars = read_scalars(run_dir)
    frames, returns = scalars["eval/return"]
    return {
        "replay": replay,
        "seed": seed,
        "overrides": overrides,
        "wall_seconds": seconds,
        "frames": int(frames[-1]),
        "solved": "solved:" in proc.stdout,
        "final_eval_return": float(returns[-1]),
        "eval_returns": list(zip(frames.tolist(), returns.tolist(), strict=True)),
        "seconds_per_call": {  # the parts this run timed (a fused replay step has no separate sample)
            part: statistics.median(scalars[f"time/{part}"][1].tolist())
            for part in TIMINGS
            if f"time/{part}" in scalars
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--replays", nargs="+", default=["impper", "per"])
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "cartpole_solve" / "cartpole_solve.json"
    )
    parser.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "cartpole_solve")
    parser.add_argument(
        "--overrides", nargs="*", default=[], help="more impper-train overrides, e.g. compile.compile=true"
    )
    args = parser.parse_args()
    results = json.loads(args.out.read_text()) if args.out.exists() else {"runs": []}
    done = {(r["replay"], r["seed"]) for r in results["runs"]}
    results.pop("machine", None)  # written by earlier versions of this script
    results["environment"] = environment()
    results["command"] = " ".join(["python", *sys.argv])
    for seed in args.seeds:
        for replay in args.replays:
            if (replay, seed) in done:
                continue
            results["runs"].append(one_run(replay, seed, args.runs_dir, args.overrides))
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
