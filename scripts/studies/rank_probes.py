"""Accuracy of rank-based Imp-PER's fresh-rank estimate (issue #36; the paper's Table 3 form).

Trains ``replay=impper_rank`` on each task and, every ``probe_every`` gradient steps, sweeps the
whole memory with the current network: the exact fresh ranks (a full sort of the fresh
:math:`|\\delta|`, rank 1 the largest) give the real probabilities
:math:`q_i = \\operatorname{rank}_i^{-\\alpha} / Z_N`. Over ``draws`` items drawn from the stored
law :math:`p` it records

* ``q_ape_rank``: :math:`|\\hat q_j - q_j| / q_j` with :math:`\\hat q_j` from the sampler's sketch
  as the loss saw it (the last sweep's, carried to now), the estimate's error;
* ``rank_ape``: the same for the ranks themselves;
* ``q_ape_stored``: :math:`|p_j - q_j| / q_j`, rank-based PER's own stale law, for contrast.

Training is split into three equal stages (Table 3). The proportional estimator's error on the
same tasks and stages is section 2a of docs/results.md (``scripts/studies/priority_probes.py``, column
"q_j (Imp-PER)"). The probe uses its own generator and only reads the buffer.

    python scripts/studies/rank_probes.py                  # cartpole and inverted_pendulum, seed 0
    python scripts/studies/rank_probes.py --report-only
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import numpy as np
import torch
from probing import train_probed

from torchrl_impper.analysis import environment
from torchrl_impper.replay import sweep_td_error
from torchrl_impper.replay.rank_impper import sketch_ranks
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
TASKS = {  # the settings of scripts/studies/priority_probes.py, so that the stages line up
    "cartpole": (["env=cartpole", "collector.total_frames=15000", "algo.eps_frames=5000"], 230),
    "inverted_pendulum": (
        ["experiment=small_ddpg", "env=inverted_pendulum", "collector.total_frames=10000"],
        250,
    ),
}
ERRORS = ("q_ape_rank", "rank_ape", "q_ape_stored")


def fresh_ranks(td: np.ndarray) -> np.ndarray:
    """Rank 1 = the largest fresh error; ties by slot, the lower first."""
    ranks = np.empty(td.size)
    ranks[np.argsort(-td, kind="stable")] = np.arange(1, td.size + 1)
    return ranks


def probe(trainer: Run, rng: np.random.Generator, draws: int) -> dict:
    replay, sampler = trainer.replay, trainer.replay.sampler
    td = sweep_td_error(replay, trainer.agent.loss.td_error, device=trainer.device).double().numpy()
    n, alpha = td.size, sampler.alpha
    z = np.sum(np.arange(1, n + 1.0) ** -alpha)
    rank = fresh_ranks(td)
    q = rank**-alpha / z
    stored = sampler.ranks().astype(np.float64) ** -alpha
    p = stored / stored.sum()
    drawn = rng.choice(n, size=draws, p=p)
    estimated = sketch_ranks(torch.from_numpy(td[drawn]), sampler.sketch()).numpy()
    q_hat = estimated**-alpha / z
    return {
        "update": trainer.counters.updates,
        "frames": trainer.counters.frames,
        "size": n,
        "q_ape_rank": float(np.mean(np.abs(q_hat - q[drawn]) / q[drawn])),
        "rank_ape": float(np.mean(np.abs(estimated - rank[drawn]) / rank[drawn])),
        "q_ape_stored": float(np.mean(np.abs(p[drawn] - q[drawn]) / q[drawn])),
        "fallback": sampler.fallback,
    }


def run_task(task: str, seed: int, args: argparse.Namespace, out: Path) -> dict:
    overrides, probe_every = TASKS[task]
    overrides = [*overrides, "replay=impper_rank", f"seed={seed}", *args.extra]
    overrides += [
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "progress=false",
        "compile.compile=false",
    ]
    _, result, records = train_probed(overrides, probe_every, partial(probe, draws=args.draws), label=task)
    record = {
        "task": task,
        "seed": seed,
        "overrides": overrides,
        "probe_every": probe_every,
        "final_eval_return": result["eval_return"],
        "probes": records,
    }
    out.write_text(json.dumps(record))
    return record


def stages(probes: list[dict], key: str) -> list[float]:
    """The mean of ``key`` over the probes of each third of training, in percent."""
    last = max(r["update"] for r in probes)
    thirds = [[r[key] for r in probes if s * last / 3 < r["update"] <= (s + 1) * last / 3] for s in range(3)]
    return [100 * float(np.mean(third)) for third in thirds]


def report(results_dir: Path, out_json: Path) -> str:
    runs = [json.loads(p.read_text()) for p in sorted(results_dir.glob("*.json"))]
    summary = {
        "environment": environment(),
        "runs": [
            {
                "task": run["task"],
                "seed": run["seed"],
                "overrides": run["overrides"],
                "probes": len(run["probes"]),
                "final_eval_return": run["final_eval_return"],
                "stages_percent": {key: stages(run["probes"], key) for key in ERRORS},
            }
            for run in runs
        ],
    }
    out_json.write_text(json.dumps(summary, indent=1))
    lines = [
        "| task | probes | q_j (rank Imp-PER) | rank_j (rank Imp-PER) | q_j from stored p_j |",
        "|---|---:|---|---|---|",
    ]
    for run in summary["runs"]:
        cells = [" / ".join(f"{v:.3g}" for v in run["stages_percent"][key]) for key in ERRORS]
        lines.append(f"| {run['task']} | {run['probes']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--draws", type=int, default=2000, help="items drawn per probe (paper: 2000)")
    parser.add_argument("--results-dir", type=Path, default=ROOT / "runs" / "rank_probes")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "rank_probes" / "rank_probes.json")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    args.results_dir.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        torch.set_num_threads(1)
        for task in args.tasks:
            out = args.results_dir / f"{task}_s{args.seed}.json"
            if not out.exists():
                record = run_task(task, args.seed, args, out)
                print(f"{task}: {len(record['probes'])} probes", flush=True)
    print(report(args.results_dir, args.out))


if __name__ == "__main__":
    main()
