"""Data utilization (paper Fig. 2, Fig. 11-14, Tables 5-8) at CPU scale: learning curves of every
replay scheme on small tasks, many seeds, then IQM / bootstrap CIs / probability of improvement.

Each run is the README's command (``python -m torchrl_impper.train``) with the cell's overrides,
in ``<runs-dir>/<cell>/<replay>_s<seed>/``; a run that finished (``done.json``) is never redone, an
interrupted one is restarted from scratch (its wall-clock must be one uninterrupted run). Runs go
seed by seed so that a partial study stays balanced. ``--jobs`` runs that many at once.

    python scripts/data_utilization.py run --jobs 2                  # every cell, 10 seeds
    python scripts/data_utilization.py run --cells cartpole --seeds 0 1
    python scripts/data_utilization.py report                       # tables + figures

``report`` writes ``docs/results/data_utilization.json`` and ``docs/results/data_utilization_*.png``
from whatever runs have finished.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DQN_REPLAYS = ("uniform", "per", "oracle", "impper")
DDPG_REPLAYS = ("uniform", "per", "impper")


@dataclass(frozen=True)
class Cell:
    """One task of the study: its training overrides and the score that counts as reached.

    ``threshold`` is gymnasium's ``reward_threshold`` for the task, fixed before any run.
    """

    name: str
    overrides: tuple[str, ...]
    replays: tuple[str, ...]
    threshold: float


_DQN = ("algo=dqn", "algo.eps_frames=5000", "eval.every_frames=2000", "eval.episodes=5")
_DDPG = ("experiment=small_ddpg", "eval.every_frames=1000", "eval.episodes=5")
CELLS = {
    cell.name: cell
    for cell in (
        Cell("cartpole", (*_DQN, "env=cartpole", "collector.total_frames=20000"), DQN_REPLAYS, 475.0),
        Cell(
            "inverted_pendulum",
            (*_DDPG, "env=inverted_pendulum", "collector.total_frames=10000", "algo.eps_frames=10000"),
            DDPG_REPLAYS,
            950.0,
        ),
        Cell("acrobot", (*_DQN, "env=acrobot", "collector.total_frames=20000"), DQN_REPLAYS, -100.0),
        Cell(
            "inverted_double_pendulum",
            (*_DDPG, "env=inverted_double_pendulum", "collector.total_frames=20000", "algo.eps_frames=20000"),
            DDPG_REPLAYS,
            9100.0,
        ),
        Cell(
            "mountaincar",
            (*_DQN, "env=mountaincar", "collector.total_frames=100000", "algo.eps_frames=20000"),
            DQN_REPLAYS,
            -110.0,
        ),
    )
}
DEFAULT_CELLS = ("cartpole", "inverted_pendulum", "acrobot", "inverted_double_pendulum")


def run_one(cell: Cell, replay: str, seed: int, runs_dir: Path) -> str:
    run_dir = runs_dir / cell.name / f"{replay}_s{seed}"
    if (run_dir / "done.json").exists():
        return f"{run_dir.name}: done before"
    shutil.rmtree(run_dir, ignore_errors=True)
    command = [
        sys.executable,
        "-m",
        "torchrl_impper.train",
        *cell.overrides,
        f"replay={replay}",
        f"seed={seed}",
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "progress=false",
        f"hydra.run.dir={run_dir}",
    ]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode:
        (run_dir / "failed.log").write_text(proc.stderr)
        return f"{cell.name}/{run_dir.name}: FAILED ({run_dir / 'failed.log'})"
    (run_dir / "done.json").write_text(json.dumps({"wall_seconds": seconds, "command": command}))
    return f"{cell.name}/{run_dir.name}: {seconds:.0f} s"


def run(args: argparse.Namespace) -> None:
    from torchrl_impper.analysis import environment

    jobs = [(CELLS[name], r, seed) for name in args.cells for seed in args.seeds for r in CELLS[name].replays]

    args.runs_dir.mkdir(parents=True, exist_ok=True)
    (args.runs_dir / "environment.json").write_text(json.dumps(environment(), indent=1))
    with ThreadPoolExecutor(args.jobs) as pool:
        for message in pool.map(lambda job: run_one(*job, args.runs_dir), jobs):
            print(message, flush=True)


def report(args: argparse.Namespace) -> None:
    from torchrl_impper.analysis import write_report

    cells = {name: CELLS[name] for name in args.cells if (args.runs_dir / name).exists()}
    write_report(
        {name: (args.runs_dir / name, cell.threshold) for name, cell in cells.items()},
        out_json=args.out,
        figure_prefix=args.out.with_suffix(""),
        baseline="per",
        candidate="impper",
        bootstrap_reps=args.reps,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, func in (("run", run), ("report", report)):
        p = sub.add_parser(name)
        p.set_defaults(func=func)
        p.add_argument("--cells", nargs="+", default=list(DEFAULT_CELLS), choices=sorted(CELLS))
        p.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "data_utilization")
    sub.choices["run"].add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    sub.choices["run"].add_argument("--jobs", type=int, default=1)
    sub.choices["report"].add_argument(
        "--out", type=Path, default=ROOT / "docs" / "results" / "data_utilization.json"
    )
    sub.choices["report"].add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
