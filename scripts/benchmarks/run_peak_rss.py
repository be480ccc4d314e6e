"""Peak resident memory of a training run on this tree against the same run on another tree
(issue #45's target: a run's peak RSS at most what it was before the issue).

Each round runs every case once per arm, the arms in turn (their order reversed every other
round). An arm is a tree and overrides: ``this`` (this tree), ``before`` (``--before``) and
``this_eager`` (this tree with ``compile.compile=false``, which parts the compile's own memory
from the rest of the change). Each run is a fresh ``python -m torchrl_impper.train`` under
``/usr/bin/time -v`` with its tree on ``PYTHONPATH`` and as the working directory, so each tree
runs its own defaults and configs, with ``progress=false`` and a ``hydra.run.dir`` of its own. The
figure is ``time``'s maximum resident set size: the largest process of the run or of those it
waited for. A benchmark, not a test; writes ``--out`` (JSON) with the machine, the versions and
each arm's commit::

    python scripts/benchmarks/run_peak_rss.py --before /root/pre45_wt \
        --out results/bench_speed/run_peak_rss.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.machine import maximum_rss

ROOT = Path(__file__).resolve().parents[2]
# each case's overrides: a fixed length (no stop at a solved return), the memory filled
CASES = {
    "cartpole_dqn": ["collector.total_frames=15000", "eval.stop_return=null"],
    "walker_ddpg_b32": [
        "experiment=paper_mujoco",
        "env=walker2d",
        "replay=impper",
        "collector.total_frames=12000",
    ],  # fmt: skip
}


def commit(tree: Path) -> str:
    return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()  # fmt: skip


def peak_of_run(tree: Path, overrides: list[str], run_dir: Path) -> tuple[int, float]:
    """``time -v``'s maximum RSS (bytes) of one run of ``tree``'s trainer, and its wall seconds."""
    command = ["/usr/bin/time", "-v", sys.executable, "-m", "torchrl_impper.train", *overrides,
               f"hydra.run.dir={run_dir}", "progress=false"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    done = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{' '.join(command)} in {tree} failed:\n{done.stderr[-4000:]}")
    return maximum_rss(done.stderr), time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", type=Path, required=True, help="the other tree (a git worktree)")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=sorted(CASES))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "results/bench_speed/run_peak_rss.json")
    args = parser.parse_args()
    # arm: (tree, overrides added to the case's)
    arms = {
        "this": (ROOT, []),
        "before": (args.before.resolve(), []),
        "this_eager": (ROOT, ["compile.compile=false"]),
    }
    runs: dict[str, dict[str, list[dict]]] = {case: {name: [] for name in arms} for case in args.cases}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for case in args.cases:
                for name in list(arms) if r % 2 == 0 else list(arms)[::-1]:
                    tree, extra = arms[name]
                    rss, wall = peak_of_run(tree, [*CASES[case], *extra], Path(tmp) / f"{case}_{name}_{r}")
                    runs[case][name].append({"peak_rss_bytes": rss, "wall_s": wall})
                    print(f"round {r} {case} {name}: {rss / 2**20:.1f} MiB, {wall:.0f} s", flush=True)
    summary = {}
    for case, by_tree in runs.items():
        peaks = {name: [x["peak_rss_bytes"] for x in by_tree[name]] for name in arms}
        summary[case] = {
            f"{name}_median_mib": statistics.median(values) / 2**20 for name, values in peaks.items()
        }
        for name in ("this", "this_eager"):  # per round, against the tree before
            ratios = [a / b for a, b in zip(peaks[name], peaks["before"], strict=True)]
            summary[case][f"{name}_over_before"] = {
                "median": statistics.median(ratios),
                "range": [min(ratios), max(ratios)],
            }
        print(case, summary[case], flush=True)
    out = {"command": " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]), "environment": environment(),
           "arms": {name: {"tree": str(tree), "commit": commit(tree), "overrides": extra}
                    for name, (tree, extra) in arms.items()},
           "cases": CASES,
           "runs": runs, "summary": summary}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
