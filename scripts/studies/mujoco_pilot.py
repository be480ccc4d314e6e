"""The MuJoCo pilots (issues #20, #34): the cost of one training step of each scheme on the paper's
MuJoCo cells, to size a study (docs/results.md sections 7 and 8) before it runs.

Each pilot run is the study cell's own command (``scripts/studies/data_utilization.py``, cells
``paper_*``, ``table8_*``) cut to ``init_random_frames + steps`` frames, with an evaluation (the
cell's episodes) every ``steps / 2`` frames. From ``time/train_seconds`` (evaluations excluded):

* ``ms_per_update``: one frame of the learning phase (collect a frame, store it, one update,
  the scheme's sweeps or refreshes amortised), over the last ``steps / 2`` frames, after the
  compile of ``compile.compile=true`` and Imp-PER's first sweep, which fall in the first half;
* ``ms_per_random_frame``: one frame of the random-action warm-up.

The projected run is ``init_random_frames`` warm-up frames, the remaining frames at
``ms_per_update``, and an upper bound on evaluation: every evaluation's episodes at the
1,000-step limit (Reacher's episodes end at 50), each step costed as a warm-up frame (an env step
and a small actor forward). Runs go ``--jobs`` at a time, as the study will.

    python scripts/studies/mujoco_pilot.py --jobs 2 --steps 2500 \
        --cells paper_walker2d paper_hopper paper_inverted_pendulum   # results/mujoco_study/mujoco_pilot.json
    python scripts/studies/mujoco_pilot.py --jobs 2 --steps 4000 \
        --out results/table8/table8_pilot.json   # issue #34's
    python scripts/studies/mujoco_pilot.py --jobs 2 --steps 4000 --cells table8_humanoid \
        --replays uniform impper \
        --out results/table8/table8_pilot_humanoid.json     # what Humanoid would cost
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from data_utilization import CELLS, MUJOCO_REPLAYS

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.runs import read_scalars, train_in_subprocess
from torchrl_impper.train import compose_job

ROOT = Path(__file__).resolve().parents[2]
EPISODE_LIMIT = {"Reacher-v5": 50}  # gymnasium's TimeLimit where it is below eval.max_steps


def pilot(cell_name: str, replay: str, steps: int, workdir: Path, study) -> dict:
    """One pilot run; ``study``: the config a study run of the cell composes (its warm-up, budget
    and evaluation cadence), composed in the main thread (Hydra's global state is not
    thread-safe)."""
    cell = CELLS[cell_name]
    run_dir = workdir / cell_name / replay
    init, budget = study.collector.init_random_frames, study.collector.total_frames
    if init % (steps // 2):  # time/train_seconds is logged at the evaluations: one must fall at init
        raise ValueError(f"--steps {steps}: steps / 2 must divide init_random_frames={init}")
    overrides = [
        *cell.overrides,
        f"replay={replay}",
        "seed=0",
        f"collector.total_frames={init + steps}",
        f"eval.every_frames={steps // 2}",
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "progress=false",
    ]
    proc, wall = train_in_subprocess(overrides, run_dir)
    if proc.returncode:
        raise RuntimeError(f"{cell_name}/{replay} failed:\n{proc.stderr[-3000:]}")
    frames, seconds = read_scalars(run_dir)["time/train_seconds"]
    at = dict(zip(frames.tolist(), seconds.tolist(), strict=True))
    random_ms = 1e3 * at[init] / init
    half = steps // 2
    update_ms = 1e3 * (at[init + steps] - at[init + half]) / (steps - half)
    evals = budget // study.eval.every_frames
    episode_steps = min(study.eval.max_steps, EPISODE_LIMIT.get(study.env.name, study.eval.max_steps))
    eval_frames = evals * study.eval.episodes * episode_steps
    projected = (init * random_ms + (budget - init) * update_ms + eval_frames * random_ms) / 1e3
    return {
        "cell": cell_name,
        "replay": replay,
        "ms_per_update": update_ms,
        "ms_per_random_frame": random_ms,
        "pilot_wall_seconds": wall,
        "projected_run_hours": projected / 3600,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--cells",
        nargs="+",
        default=[
            "table8_inverted_pendulum",
            "table8_inverted_double_pendulum",
            "table8_reacher",
            "table8_hopper",
        ],
    )
    parser.add_argument("--replays", nargs="+", default=list(MUJOCO_REPLAYS))
    parser.add_argument("--steps", type=int, default=5_000, help="learning-phase frames per pilot run")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=5, help="seeds per scheme in the study")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "table8" / "table8_pilot.json")
    args = parser.parse_args()
    jobs = [(cell, replay) for cell in args.cells for replay in args.replays]
    studies = [compose_job([*CELLS[cell].overrides, f"replay={replay}"]) for cell, replay in jobs]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda job, study: pilot(*job, args.steps, Path(tmp), study), jobs, studies))
    per_cell = {
        cell: args.seeds * sum(r["projected_run_hours"] for r in rows if r["cell"] == cell)
        for cell in args.cells
    }
    results = {
        "environment": environment(),
        "command": " ".join(["python", *sys.argv]),
        "runs": rows,
        "study_run_hours_per_cell": per_cell,
    }
    args.out.write_text(json.dumps(results, indent=1))
    for r in rows:
        print(
            f"{r['cell']:>24} {r['replay']:>8}: {r['ms_per_update']:.2f} ms/update, "
            f"{r['ms_per_random_frame']:.2f} ms/warm-up frame, {r['projected_run_hours']:.2f} h/run"
        )
    print({cell: round(hours, 1) for cell, hours in per_cell.items()})


if __name__ == "__main__":
    main()
