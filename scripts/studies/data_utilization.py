"""Data utilization (paper Fig. 2, Fig. 11-14, Tables 5-8) at CPU scale: learning curves of every
replay scheme on small tasks, many seeds, then IQM / bootstrap CIs / probability of improvement.

Each run is the README's command (``python -m torchrl_impper.train``) with the cell's overrides,
in ``<runs-dir>/<cell>/<scheme>_s<seed>/``, a scheme being a replay config or one of
:data:`~torchrl_impper.analysis.variants.VARIANTS` (a replay config with overrides); a run that
finished (``done.json``) is never redone, an interrupted one is restarted from scratch (its
wall-clock must be one uninterrupted run). Runs go seed by seed so that a partial study stays
balanced. ``--jobs`` runs that many at once, and runners started later on the same runs directory
share the remaining work (a lock per run). Each ``done.json`` records the run's wall-clock,
command, machine, versions, commit and load average.

    python scripts/studies/data_utilization.py run --jobs 2                  # every cell, 10 seeds
    python scripts/studies/data_utilization.py run --cells cartpole --seeds 0 1
    python scripts/studies/data_utilization.py report                       # tables + figures

Issue #12's regime search (docs/results.md section 6B) keeps its runs in the repository, so these
resume it and regenerate its report (``--replays oracle`` for stage B2):

    python scripts/studies/data_utilization.py run --cells cartpole_spl32 cartpole_spl8 cartpole_spl2 \
        acrobot_spl32 acrobot_spl8 acrobot_spl2 minatar_breakout --seeds 0 1 2 --jobs 2 \
        --runs-dir results/regime_search/runs
    python scripts/studies/data_utilization.py report --runs-dir results/regime_search/runs \
        --cells cartpole_spl32 cartpole_spl8 cartpole_spl2 acrobot_spl32 acrobot_spl8 \
        acrobot_spl2 minatar_breakout --out results/regime_search/regime_search.json

Without ``--out``, ``report`` writes ``results/data_utilization/data_utilization.json`` and its ``.png``
from whatever runs have finished.
"""

from __future__ import annotations

import argparse
import fcntl
import itertools
import json
import math
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
from scipy.stats import trim_mean

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.curves import first_reach, normalized_auc, value_at
from torchrl_impper.analysis.plotting import plot_iqm_curves
from torchrl_impper.analysis.runs import Run, curves_on_grid, find_runs, train_in_subprocess
from torchrl_impper.analysis.stats import gap_split, half_the_gap, iqm_with_ci, probability_of_improvement
from torchrl_impper.analysis.variants import replay_overrides

ROOT = Path(__file__).resolve().parents[2]
BUDGET_FRACTIONS = (0.25, 0.5, 1.0)

DQN_REPLAYS = ("uniform", "per", "oracle", "impper")
DDPG_REPLAYS = ("uniform", "per", "impper")
RANK_REPLAYS = ("uniform", "per_rank", "impper_rank", "oracle_rank")  # issue #36
# issue #49 (docs/results.md section 9j): rank-based LaBER beside the rank schemes and proportional PER
LABER_REPLAYS = ("per", "per_rank", "per_rank_exact", "impper_rank", "oracle_rank", "laber_rank")
ALL_REPLAYS = (
    "uniform",
    "per",
    "oracle",
    "impper",
    "laber",
    "impper_sn",
    *RANK_REPLAYS[1:],
    "per_rank_exact",
    "laber_rank",
)
COLORS = {
    "uniform": "C0",
    "per": "C1",
    "oracle": "C2",
    "impper": "C3",
    "laber": "C4",
    "impper_sn": "C5",
    "per_rank": "C6",
    "impper_rank": "C7",
    "oracle_rank": "C8",
    "per_rank_exact": "C9",
    "laber_rank": "k",
}
# (better, worse): the comparisons the report makes where both ran, P(first > second)
PAIRS = (
    ("per", "uniform"),
    ("oracle", "per"),
    ("impper", "per"),
    ("laber", "per"),
    ("impper_sn", "per"),
    ("impper", "impper_sn"),
    ("per_rank", "uniform"),
    ("impper_rank", "per_rank"),
    ("oracle_rank", "per_rank"),
    ("per_rank", "per"),
    ("per_rank_exact", "per_rank"),
    ("laber_rank", "per_rank"),
    ("laber_rank", "per_rank_exact"),
    ("oracle_rank", "laber_rank"),
)
# the staleness metrics an Imp-PER or oracle run logs at each sweep (docs/training.md, Metrics)
STALENESS = (
    "sweep/tv_distance",
    "sweep/kl_real_stored",
    "sweep/mean_age_frames",
    "sweep/mean_age_updates",
    "sweep/never_replayed",
)


@dataclass(frozen=True)
class Cell:
    """One task of the study: its training overrides and the score that counts as reached.

    ``threshold`` is gymnasium's ``reward_threshold`` for the task where it has one, and was fixed
    before any run.
    """

    name: str
    overrides: tuple[str, ...]
    replays: tuple[str, ...]
    threshold: float
    paper: dict[str, float] | None = None  # the paper's best score per scheme (Table 8)
    verdict_metric: str = "best_return"  # the metric the verdict rule reads, fixed before the runs
    # the verdict's (correction, baseline, oracle): issue #36's rank cell reads the rank schemes
    compared: tuple[str, str, str] = ("impper", "per", "oracle")
    # the highest return an episode can score, where the report's runs reach it (issue #48)
    ceiling: float | None = None


# eager: the study's DQN runs were made before compile.compile=true became the default, and a rerun
# reproduces them only on the same arithmetic (small_ddpg, the DDPG cells' preset, is eager too)
_DQN = (
    "algo=dqn",
    "algo.eps_frames=5000",
    "eval.every_frames=2000",
    "eval.episodes=5",
    "compile.compile=false",
)
_DDPG = ("experiment=small_ddpg", "eval.every_frames=1000", "eval.episodes=5")
# MountainCar: rl-baselines3-zoo's tuned DQN (batch 128, lr 4e-3, 256x256, target every 600, 20%
# epsilon decay to 0.07, train every 16 frames), scaled to fit 2 cores: 1e5 frames (zoo: 1.2e5) and
# 2 updates per 16 frames (zoo: 8; CleanRL's classic-control DQN: 1 per 10). Pilots here, which
# are not part of the study: the zoo's 8 updates at 6e4 frames (2 seeds) and 4 updates at 1e5
# (1 seed) stayed at -200, so frames were kept and the costly updates cut.
_MOUNTAINCAR = (
    "algo=dqn",
    "compile.compile=false",  # eager, as its runs were made (see _DQN)
    "env=mountaincar",
    "collector.frames_per_batch=16",
    "collector.updates_per_batch=2",
    "replay.batch_size=128",
    "algo.lr=4e-3",
    "algo.hidden=[256,256]",
    "algo.target_update_every=600",
    "algo.eps_frames=20000",
    "algo.eps_end=0.07",
    "eval.every_frames=4000",
    "eval.episodes=5",
)
CELLS = {
    cell.name: cell
    for cell in (
        Cell("cartpole", (*_DQN, "env=cartpole", "collector.total_frames=20000"), DQN_REPLAYS, 475.0),
        Cell(
            "inverted_pendulum",
            (*_DDPG, "env=inverted_pendulum", "collector.total_frames=10000", "algo.noise_frames=10000"),
            DDPG_REPLAYS,
            950.0,
        ),
        Cell(
            "inverted_double_pendulum",
            (
                *_DDPG,
                "env=inverted_double_pendulum",
                "collector.total_frames=20000",
                "algo.noise_frames=20000",
            ),
            DDPG_REPLAYS,
            9100.0,
        ),
        Cell("mountaincar", (*_MOUNTAINCAR, "collector.total_frames=100000"), DQN_REPLAYS, -110.0),
    )
}
DEFAULT_CELLS = ("cartpole", "inverted_pendulum", "mountaincar", "inverted_double_pendulum")


def samples_per_lifetime_cell(task: str, overrides: tuple[str, ...], threshold: float, spl: int) -> Cell:
    """Issue #12's regime search: ``spl`` samples drawn per item lifetime (batch 32 x updates per
    frame; an item lives ``capacity`` frames whatever the memory size) at a fixed 20k gradient
    steps, 10 per collector batch of ``frames_per_batch = 320 / spl`` frames, so
    ``2000 x frames_per_batch`` frames in all (20k, 80k, 320k). Exploration decays over the
    first quarter of the frames and the policy is evaluated ten times, as in the ``cartpole``
    cell (which is ``spl = 32``)."""
    frames_per_batch = 320 // spl
    frames = 2_000 * frames_per_batch
    return Cell(
        f"{task}_spl{spl}",
        (
            *overrides,
            f"collector.frames_per_batch={frames_per_batch}",
            "collector.updates_per_batch=10",
            f"collector.total_frames={frames}",
            f"algo.eps_frames={frames // 4}",
            f"eval.every_frames={frames // 10}",
            "eval.episodes=5",
        ),
        ("uniform", "per", "impper"),
        threshold,
    )


for _spl in (32, 8, 2):
    for _cell in (
        samples_per_lifetime_cell("cartpole", ("algo=dqn", "env=cartpole"), 475.0, _spl),
        samples_per_lifetime_cell("acrobot", ("algo=dqn", "env=acrobot"), -100.0, _spl),
    ):
        CELLS[_cell.name] = _cell
# Issue #12's MinAtar cell: experiment=minatar_small as configured (1e5 frames, one update per
# frame, a memory of 1e5 that keeps every item for the whole run, so a stored priority can be as
# old as the run). MinAtar has no reward_threshold: 10 was fixed before any run; only the
# frames-to-threshold metric reads it, the pass rules read the area under the curve.
CELLS["minatar_breakout"] = Cell(
    "minatar_breakout",
    ("experiment=minatar_small", "env=minatar_breakout"),
    ("uniform", "per", "impper"),
    10.0,
)

# Issue #20 (docs/results.md section 7): the paper's MuJoCo claim, DDPG at experiment=paper_mujoco
# as it stands (Table 2, section 4.1), 3e5 environment steps, the oracle refreshing every stored
# priority every R = 100 steps (a memory of 1e4: one pass over 1e4 items). Each cell's threshold
# is Org-PER's best score in Table 8 (frames to reach it: the paper's data utilization), and
# ``paper`` holds Table 8's best scores (Vanilla-ER, Org-PER, Imp-PER), fixed before any run.
_PAPER_MUJOCO = (
    "experiment=paper_mujoco",
    "collector.total_frames=300000",
    "replay.refresh_every=100",
    "algo.noise_frames=1000000",  # as the runs were made: paper_mujoco annealed then (issue #34)
)
MUJOCO_REPLAYS = ("uniform", "per", "impper", "oracle")
for _task, _env, _table8 in (
    ("walker2d", "walker2d", {"uniform": 500.0, "per": 800.0, "impper": 1360.0}),
    ("hopper", "hopper", {"uniform": 650.0, "per": 800.0, "impper": 950.0}),
    ("inverted_pendulum", "inverted_pendulum", {"uniform": 120.0, "per": 105.0, "impper": 275.0}),
):
    CELLS[f"paper_{_task}"] = Cell(
        f"paper_{_task}", (*_PAPER_MUJOCO, f"env={_env}"), MUJOCO_REPLAYS, _table8["per"], _table8
    )

# Issue #34 (docs/results.md section 8): the rest of Table 8 at experiment=paper_mujoco as it
# stands since #34 (the OU noise not annealed, Table 2) on the fast loop (#32: compiled), the
# oracle refreshing every stored priority every R = 10 steps, 20 greedy episodes per evaluation
# every 1e4 frames. The verdict reads the mean of the last 5 evaluations (``last5_return``); the
# paper's best score is reported beside it, marked as biased upward. Thresholds: Org-PER's Table 8
# score, as in section 7. ``table8_inverted_pendulum_eps8`` is the pre-registered weight-scale
# check: PER and Imp-PER with Adam eps = 1e-8 instead of the DDQN preset's 1e-4.
_TABLE8 = (
    "experiment=paper_mujoco",
    "replay.refresh_every=10",
    "eval.episodes=20",
    "eval.every_frames=10000",
)
# The ceilings (issue #48): 1,000 steps of InvertedPendulum's reward 1, and of InvertedDoublePendulum's
# 10 - 0.01 x^2 - (y_tip - 2)^2 - (a velocity penalty >= 0), at most 9.36 a step: the tip is at most
# y = 1.2 high (both poles upright). Reacher's reward, -|fingertip - target| - 0.1 |a|^2, is at most
# 0 a step, so its return is at most 0 (docs/results.md section 8c says when this bound was added).
CEILINGS = {"inverted_pendulum": 1000.0, "inverted_double_pendulum": 9360.0, "reacher": 0.0}
for _task, _frames, _table8 in (
    ("inverted_pendulum", 100_000, {"uniform": 120.0, "per": 105.0, "impper": 275.0}),
    ("inverted_double_pendulum", 100_000, {"uniform": 300.0, "per": 275.0, "impper": 312.0}),
    ("reacher", 100_000, {"uniform": -9.0, "per": -10.0, "impper": -10.0}),
    ("hopper", 300_000, {"uniform": 650.0, "per": 800.0, "impper": 950.0}),
    ("humanoid", 1_000_000, {"uniform": 284.0, "per": 195.0, "impper": 271.0}),  # piloted, not run
):
    CELLS[f"table8_{_task}"] = Cell(
        f"table8_{_task}",
        (*_TABLE8, f"env={_task}", f"collector.total_frames={_frames}"),
        MUJOCO_REPLAYS,
        _table8["per"],
        _table8,
        verdict_metric="last5_return",
        ceiling=CEILINGS.get(_task),
    )
# issue #36's study (docs/results.md section 9, designed before its runs): the `cartpole` cell's
# learner under rank-based PER, its Imp-PER correction and its oracle (R = 10)
CELLS["rank_cartpole"] = Cell(
    "rank_cartpole",
    (*CELLS["cartpole"].overrides, "replay.refresh_every=10"),
    RANK_REPLAYS,
    CELLS["cartpole"].threshold,
    verdict_metric="auc",  # section 4's CartPole metric
    compared=("impper_rank", "per_rank", "oracle_rank"),
)
# issue #49's CartPole and MinAtar Breakout cells (docs/results.md section 9j, designed before
# their runs): rank-based LaBER against the rank schemes, on rank_cartpole's and
# minatar_breakout's learners; the oracle refreshes every 10 steps on CartPole (as rank_cartpole)
# and every 2,000 on MinAtar (minatar_small's refresh_every: a refresh sweeps 1e5 items)
for _name, _base, _replays in (
    ("laber_cartpole", CELLS["rank_cartpole"], LABER_REPLAYS),
    ("laber_minatar", CELLS["minatar_breakout"], ("per_rank", "laber_rank", "oracle_rank")),
):
    CELLS[_name] = Cell(
        _name,
        _base.overrides,
        _replays,
        _base.threshold,
        verdict_metric="auc",  # section 4's metric, as rank_cartpole's
        compared=("laber_rank", "per_rank", "oracle_rank"),
    )
_IP = CELLS["table8_inverted_pendulum"]
CELLS["table8_inverted_pendulum_eps8"] = Cell(
    "table8_inverted_pendulum_eps8",
    (*_IP.overrides, "algo.adam_eps=1e-8"),
    ("per", "impper"),
    _IP.threshold,
    _IP.paper,
    verdict_metric="last5_return",
    ceiling=_IP.ceiling,
)


@contextmanager
def claimed(run_dir: Path):
    """Yields whether this process holds ``run_dir``'s lock: several runners can share one runs
    directory, each skipping the runs another is making. The OS drops the lock when its holder
    dies, so an interrupted run is free to be restarted."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.with_name(run_dir.name + ".lock"), "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True


def run_one(cell: Cell, replay: str, seed: int, runs_dir: Path) -> str:
    run_dir = runs_dir / cell.name / f"{replay}_s{seed}"
    with claimed(run_dir) as mine:
        if not mine:
            return f"{cell.name}/{run_dir.name}: being made by another runner"
        if (run_dir / "done.json").exists():
            return f"{cell.name}/{run_dir.name}: done before"
        return make_run(cell, replay, seed, run_dir)


def make_run(cell: Cell, replay: str, seed: int, run_dir: Path) -> str:
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    overrides = [
        *cell.overrides,
        *replay_overrides(replay),
        f"seed={seed}",
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "progress=false",
    ]
    commit = environment()["commit"]  # the code the run started on (a study spans commits)
    proc, seconds = train_in_subprocess(overrides, run_dir)
    if proc.returncode:
        (run_dir / "failed.log").write_text(proc.stderr)
        return f"{cell.name}/{run_dir.name}: FAILED ({run_dir / 'failed.log'})"
    record = {
        "wall_seconds": seconds,
        "command": proc.args,
        "commit_at_start": commit,
        "environment": environment(),
    }
    (run_dir / "done.json").write_text(json.dumps(record, indent=1))
    return f"{cell.name}/{run_dir.name}: {seconds:.0f} s"


def run(args: argparse.Namespace) -> None:
    jobs = [  # seed by seed across the cells, so that a partial study stays balanced
        (CELLS[name], r, seed)
        for seed in args.seeds
        for name in args.cells
        for r in (args.replays or CELLS[name].replays)
    ]

    with ThreadPoolExecutor(args.jobs) as pool:
        for message in pool.map(lambda job: run_one(*job, args.runs_dir), jobs):
            print(message, flush=True)


def run_metrics(run: Run, cell: Cell) -> dict[str, float]:
    """One run's summary: greedy return at fixed budgets, normalised AUC, final and best greedy
    return (the best is the paper's Table 8 metric: a max over evaluations, so biased upward, and
    more so the more evaluations and the noisier they are; every scheme has the same cadence), the
    online return (mean of the exploring policy's logged episode returns over the whole run), and
    frames and wall-clock seconds (evaluations excluded) to the cell's threshold. A run that never
    reached it is censored at its budget and at its total seconds (lower bounds); ``reached`` says
    which."""
    frames, returns = run.curve("eval/return")
    seconds_frames, seconds = run.curve("time/train_seconds")
    budget = float(run.get("collector.total_frames"))
    reach = first_reach(frames, returns, cell.threshold)
    reached = bool(np.isfinite(reach))
    metrics = {
        f"return_at_{int(f * 100)}pct": value_at(frames, returns, f * budget) for f in BUDGET_FRACTIONS
    }
    metrics.update(
        auc=normalized_auc(frames, returns),
        final_return=float(returns[-1]),
        last5_return=float(np.mean(returns[-5:])),  # issue #34's primary metric
        best_return=float(np.max(returns)),
        online_return=float(np.mean(run.curve("train/episode_return")[1])),
        frames_to_threshold=reach if reached else budget,
        seconds_to_threshold=value_at(seconds_frames, seconds, reach) if reached else float(seconds[-1]),
        reached=float(reached),
    )
    return metrics


# Issue #48: the bootstrap is enumerated where it is small enough. A group of n runs has n^n
# equally likely resamples, C(2n - 1, n) distinct ones; a pair of groups, the product.
EXACT_LIMIT = 1_000_000  # the most distinct resamples (or pairs of them) enumerated
CI_LEVELS = (Fraction(1, 40), Fraction(39, 40))  # the 2.5% and 97.5% quantiles: a 95% CI


def distinct_resamples(n: int) -> int:
    """The number of distinct bootstrap resamples of ``n`` runs, C(2n - 1, n) (multisets of size
    n drawn from n runs)."""
    return math.comb(2 * n - 1, n)


def resamples(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every distinct bootstrap resample of ``n`` runs: ``draws`` (one sorted index multiset
    i_1 <= ... <= i_n a row), ``counts`` (c_i, the times run i is drawn) and ``ways``, the number of
    the n^n equally likely ordered draws that give it, n! / prod_i c_i! (the multinomial
    coefficient; ``ways`` sums to n^n)."""
    draws = np.array(list(itertools.combinations_with_replacement(range(n), n)), dtype=np.int64)
    counts = np.stack([np.bincount(row, minlength=n) for row in draws])
    ways = [math.factorial(n) // math.prod(math.factorial(int(c)) for c in row) for row in counts]
    return draws, counts, np.array(ways, dtype=np.int64)


def quantiles_of(
    values: np.ndarray, ways: np.ndarray, levels: tuple[Fraction, ...] = CI_LEVELS
) -> list[float]:
    """The quantiles of the discrete distribution that puts weight ``ways[k] / sum(ways)`` on
    ``values[k]``: at level q, the smallest v with P(V <= v) >= q (the inverse of the CDF, as a
    sampled bootstrap's percentile tends to with the number of resamples), in integer arithmetic."""
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(ways[order])
    total = int(cumulative[-1])
    need = [-(-q.numerator * total // q.denominator) for q in levels]  # ceil(q * total)
    return [float(values[order][np.searchsorted(cumulative, k)]) for k in need]


def exact_iqm(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact bootstrap distribution of the IQM (the 25%-trimmed mean, rliable's) of ``x``:
    the IQM of each distinct resample and its number of ordered draws."""
    draws, _, ways = resamples(len(x))
    return trim_mean(np.sort(x)[draws], 0.25, axis=1), ways


def exact_improvement(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact bootstrap distribution of P(X > Y) = (1/mn) sum_ij S(x_i, y_j), S = 1 if
    x_i > y_j, 1/2 on a tie, 0 otherwise, x and y resampled independently (rliable's
    ``StratifiedIndependentBootstrap``): a resample drawing x_i c_i times and y_j d_j times gives
    c^T S d / (mn), with the product of the two resamples' numbers of draws."""
    _, cx, wx = resamples(len(x))
    _, cy, wy = resamples(len(y))
    s = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    return (cx @ s @ cy.T / (len(x) * len(y))).ravel(), np.outer(wx, wy).ravel()


def iqm_ci(x: np.ndarray, reps: int) -> dict:
    """The IQM of ``x`` with its 95% bootstrap CI: the exact one's quantiles where ``x``'s
    distinct resamples are at most ``EXACT_LIMIT``, else rliable's, from ``reps`` resamples."""
    x = np.asarray(x, dtype=np.float64)
    if distinct_resamples(len(x)) > EXACT_LIMIT:
        return {**iqm_with_ci({"x": x}, reps=reps)["x"], "bootstrap": f"{reps} resamples"}
    ci = quantiles_of(*exact_iqm(x))
    return {"iqm": float(trim_mean(x, 0.25)), "ci": ci, "runs": len(x), "bootstrap": "exact"}


def improvement_ci(x: np.ndarray, y: np.ndarray, reps: int) -> dict:
    """P(X > Y) with its 95% bootstrap CI: exact where the pairs of distinct resamples are at most
    ``EXACT_LIMIT``, else rliable's, from ``reps`` resamples."""
    x, y = (np.asarray(v, dtype=np.float64) for v in (x, y))
    if distinct_resamples(len(x)) * distinct_resamples(len(y)) > EXACT_LIMIT:
        return {**probability_of_improvement(x, y, reps=reps), "bootstrap": f"{reps} resamples"}
    point = float(np.mean((x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])))
    return {"p": point, "ci": quantiles_of(*exact_improvement(x, y)), "bootstrap": "exact"}


def summarize_cell(cell: Cell, runs: dict[str, list[Run]], reps: int) -> dict:
    """Per replay and metric: the IQM and 95% CI over seeds, and P(Imp-PER > PER); ``runs`` keeps
    each seed's own metrics."""
    per_run = {replay: [run_metrics(r, cell) for r in group] for replay, group in runs.items()}
    out = {
        "threshold": cell.threshold,
        "paper_best_score": cell.paper,
        "budget_frames": float(next(iter(runs.values()))[0].get("collector.total_frames")),
        "reached": {replay: float(np.mean([r["reached"] for r in rows])) for replay, rows in per_run.items()},
        "metrics": {},
        "runs": {
            replay: [{"seed": run.get("seed"), **row} for run, row in zip(runs[replay], rows, strict=True)]
            for replay, rows in per_run.items()
        },
    }
    for metric in (m for m in next(iter(per_run.values()))[0] if m != "reached"):
        scores = {replay: np.array([r[metric] for r in rows]) for replay, rows in per_run.items()}
        out["metrics"][metric] = {replay: iqm_ci(x, reps) for replay, x in scores.items()}
        sign = -1.0 if metric.endswith("to_threshold") else 1.0  # fewer frames / seconds is better
        for better, worse in PAIRS:
            if better in scores and worse in scores:
                out["metrics"][metric][f"p_{better}_better_than_{worse}"] = improvement_ci(
                    sign * scores[better], sign * scores[worse], reps
                )
    stale = {replay: staleness_of(group) for replay, group in runs.items()}
    out["staleness"] = {replay: values for replay, values in stale.items() if values}
    rule = (claimed_gain(cell), cell.compared, cell.ceiling)
    out["verdict"] = verdict(out["metrics"], cell.verdict_metric, *rule)
    if cell.paper and cell.verdict_metric != "best_return":  # the paper's own metric beside it (#48)
        out["verdict_best_return"] = verdict(out["metrics"], "best_return", *rule)
    if cell.compared[0] == "laber_rank" and {"per_rank", "laber_rank"} <= set(per_run):
        out["laber_verdict"] = laber_verdict(out, cell.verdict_metric, reps)
    return out


def better_word(row: dict, a: str, b: str) -> str:
    """Section 9j's rule for ``a`` against ``b`` on one metric's ``row`` (higher is better): "beats
    b" if a's IQM is above b's and the CI of P(a > b) lies above 0.5; "worse than b" if a's IQM is
    below b's and the CI lies below 0.5; else "not detected"."""
    lo, hi = row[f"p_{a}_better_than_{b}"]["ci"]
    if row[a]["iqm"] > row[b]["iqm"] and lo > 0.5:
        return f"beats {b}"
    return f"worse than {b}" if row[a]["iqm"] < row[b]["iqm"] and hi < 0.5 else "not detected"


ORACLE_SEEDS_FOR_GAP = 3  # section 9j: with fewer, rule 2 is reported as not measured


def laber_verdict(summary: dict, metric: str, reps: int) -> dict[str, object]:
    """docs/results.md section 9j's rule (issue #49, written before the runs) on ``metric`` of a
    cell's :func:`summarize_cell` ``summary``:

    1. ``laber_rank`` against ``per_rank``, and against ``per_rank_exact`` where it ran, by
       :func:`better_word`;
    2. where ``oracle_rank`` ran: whether it beats ``per_rank`` (:func:`better_word`: is there a
       gap to close), section 9f's split of that gap on the IQM of ``metric`` (G = I(oracle_rank)
       - I(per_rank), E = I(laber_rank) - I(per_rank), D = E - G / 2, with its bootstrap) and
       its rule 1 on the CI of D, and "the oracle still beats laber_rank" if the CI of
       P(oracle_rank > laber_rank) lies above 0.5, else "not detected". With fewer than
       ``ORACLE_SEEDS_FOR_GAP`` oracle_rank runs, rule 2 is "not measured"."""
    row, runs = summary["metrics"][metric], summary["runs"]
    out: dict[str, object] = {"metric": metric, "vs_per_rank": better_word(row, "laber_rank", "per_rank")}
    if "per_rank_exact" in row:
        out["vs_exact_order"] = better_word(row, "laber_rank", "per_rank_exact")
    if "oracle_rank" in row and len(runs["oracle_rank"]) < ORACLE_SEEDS_FOR_GAP:
        out["gap"] = f"not measured: fewer than {ORACLE_SEEDS_FOR_GAP} oracle_rank seeds"
    elif "oracle_rank" in row:
        negated = {s: [-r[metric] for r in runs[s]] for s in ("per_rank", "laber_rank", "oracle_rank")}
        split = gap_split(negated["per_rank"], negated["laber_rank"], negated["oracle_rank"], reps=reps)
        out["oracle_vs_per_rank"] = better_word(row, "oracle_rank", "per_rank")
        out["gap_split"] = split
        out["half_the_gap"] = half_the_gap(split)
        left = row["p_oracle_rank_better_than_laber_rank"]["ci"][0] > 0.5
        out["oracle"] = "the oracle still beats laber_rank" if left else "not detected"
    return out


def laber_words(rule: dict) -> str:
    """:func:`laber_verdict`'s result as one line: its words, and the gap split's G, E and D with
    their CIs where it ran."""
    words = [f"{k}: {v}" for k, v in rule.items() if isinstance(v, str)]
    split = rule.get("gap_split")
    if isinstance(split, dict):
        words += [
            f"{name} {split[key]['value']:.4g} [{split[key]['ci'][0]:.4g}, {split[key]['ci'][1]:.4g}]"
            for key, name in (("gap", "G"), ("closed", "E"), ("d", "D"))
        ]
    return "; ".join(words)


def claimed_gain(cell: Cell) -> float | None:
    """Table 8's gain of Imp-PER over Org-PER, (impper - per) / |per|, where the cell has it."""
    if not cell.paper:
        return None
    return (cell.paper["impper"] - cell.paper["per"]) / abs(cell.paper["per"])


NOT_TESTABLE = "not testable at the ceiling"
# IQMs within this fraction of the ceiling are at it: InvertedDoublePendulum's greedy episodes that
# stay up score 9,359.1-9,359.9 of its 9,360
CEILING_TOLERANCE = 1e-3


def at_ceiling(row: dict, ceiling: float | None) -> bool:
    """Whether every scheme's IQM in ``row`` (one metric's) is at ``ceiling`` (within
    ``CEILING_TOLERANCE`` of it): then no scheme can be above the others, and a gain of one over
    another is fixed at 0 by the task, not measured (issue #48)."""
    iqms = [value["iqm"] for key, value in row.items() if not key.startswith("p_")]
    if ceiling is None or not iqms:
        return False
    return all(iqm >= ceiling - CEILING_TOLERANCE * abs(ceiling) for iqm in iqms)


def claim_word(row: dict, correction: str, baseline: str, claimed_gain: float | None) -> str:
    """Issue #20's rule on one metric's ``row``: the claim **reproduces** if the correction's IQM is
    above the baseline's and the 95% CI [lo, hi] of P(correction > baseline) lies above 0.5. Else
    the words follow the CI (the project's rule, issue #48): **refuted at this scale** where
    hi < 0.5 (the correction is worse), **not detected** where the CI contains 0.5. Where the paper
    claims no gain (``claimed_gain == 0``, Reacher) it reproduces if lo <= 0.5 <= hi and is refuted
    where the CI lies on either side of 0.5."""
    lo, hi = row[f"p_{correction}_better_than_{baseline}"]["ci"]
    if claimed_gain == 0:
        return "reproduces" if lo <= 0.5 <= hi else "refuted at this scale"
    if row[correction]["iqm"] > row[baseline]["iqm"] and lo > 0.5:
        return "reproduces"
    return "refuted at this scale" if hi < 0.5 else "not detected"


def verdict(
    metrics: dict,
    metric: str = "best_return",
    claimed_gain: float | None = None,
    compared: tuple[str, str, str] = ("impper", "per", "oracle"),
    ceiling: float | None = None,
) -> dict[str, str] | None:
    """The rule fixed before the runs (docs/results.md sections 7, 8 and 9c) on ``metric``, for
    ``compared = (correction, baseline, oracle)``, by default ``(impper, per, oracle)``: the claim's
    word by ``claim_word``, or **not testable at the ceiling** where every scheme's IQM is at the
    task's ``ceiling`` (``at_ceiling``). Apart from that: whether the oracle beats the baseline
    (the CI of P(oracle > baseline) above 0.5), or there was nothing for a correction to fix (not
    testable at the ceiling either). A correction the paper does not claim (section 9c's rank
    one) "helps" where the claim would reproduce, else "does not help" (cliffwalk_study's words).
    ``seeds`` gives each scheme's number of runs: a scheme with few seeds makes its interval wide
    and its clause weak."""
    correction, baseline, oracle = compared
    row = metrics.get(metric, {})
    if f"p_{correction}_better_than_{baseline}" not in row:
        return None
    capped = at_ceiling(row, ceiling)
    claim = NOT_TESTABLE if capped else claim_word(row, correction, baseline, claimed_gain)
    if correction == "impper":  # the paper's claim
        out = {"metric": metric, "claim": claim}
    else:
        out = {"metric": metric, "correction": "helps" if claim == "reproduces" else "does not help"}
    if f"p_{oracle}_better_than_{baseline}" in row:
        name = "PER" if baseline == "per" else baseline
        beats = row[f"p_{oracle}_better_than_{baseline}"]["ci"][0] > 0.5
        words = f"beats {name}" if beats else f"does not beat {name}: nothing was there to correct"
        out["oracle"] = NOT_TESTABLE if capped else words
    out["seeds"] = ", ".join(f"{k} {v['runs']}" for k, v in row.items() if not k.startswith("p_"))
    return out


def staleness_of(runs: list[Run]) -> dict[str, float]:
    """Each staleness metric's mean over a run's sweeps, then the median over runs (the sweeps of
    Imp-PER's refits and the oracle's refreshes; empty for schemes that never sweep)."""
    out = {}
    for metric in STALENESS:
        means = [float(np.mean(r.curve(metric)[1])) for r in runs if metric in r.scalars]
        if means:
            out[metric.removeprefix("sweep/")] = float(np.median(means))
    return out


def mean_gain(cells: dict[str, dict], metric: str, reps: int = 2000, seed: int = 0) -> dict | None:
    """The paper's summary statistic ("+51% (mujoco)", the plain mean of Table 8's gains) over the
    summarised ``cells`` that ran both PER and Imp-PER: the mean over tasks of
    (IQM_impper - IQM_per) / |IQM_per| on ``metric``,
    with a 95% CI from a stratified bootstrap (each task's and scheme's seeds resampled with
    replacement, ``reps`` times). The IQM is the 25%-trimmed mean, rliable's."""
    scores = {
        name: {s: np.array([row[metric] for row in cell["runs"][s]]) for s in ("per", "impper")}
        for name, cell in cells.items()
        if {"per", "impper"} <= set(cell["runs"])
    }
    if not scores:
        return None

    def gain(sample: dict[str, dict[str, np.ndarray]]) -> float:
        per_task = []
        for task in sample.values():
            per, impper = (trim_mean(task[s], 0.25) for s in ("per", "impper"))
            per_task.append((impper - per) / abs(per))
        return float(np.mean(per_task))

    rng = np.random.default_rng(seed)
    boot = [
        gain({t: {s: rng.choice(x, size=x.size) for s, x in task.items()} for t, task in scores.items()})
        for _ in range(reps)
    ]
    return {
        "metric": metric,
        "tasks": sorted(scores),
        "mean_gain": gain(scores),
        "ci": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
        "per_iqm": {t: float(trim_mean(task["per"], 0.25)) for t, task in sorted(scores.items())},
    }


def largest_mean_gain(per_iqm: dict[str, float], ceilings: dict[str, float | None]) -> float:
    """The largest mean gain PER's IQMs leave room for: the mean over tasks of
    (ceiling - IQM_per) / |IQM_per|, Imp-PER's IQM at the ceiling (every seed there); infinite
    where a task has no ceiling (issue #48)."""
    room = [(c - v) / abs(v) if (c := ceilings.get(t)) is not None else math.inf for t, v in per_iqm.items()]
    return float(np.mean(room))


def summary_verdict(ci: list[float], paper: float, most: float) -> str:
    """The design's rule for the paper's summary, set against the paper's own mean gain over the
    same tasks (issue #48): **not testable at the ceiling** if even the largest gain the runs leave
    room for (``most``) is below ``paper`` (the ceilings fix the outcome); else **refuted** if the
    CI's upper end is below ``paper``, **consistent** if the CI reaches ``paper`` and lies above 0
    (the design's two words), **not detected** where it reaches both 0 and ``paper``."""
    if most < paper:
        return NOT_TESTABLE
    if ci[1] < paper:
        return "refuted"
    return "consistent" if ci[0] > 0 else "not detected"


def against_paper(gain: dict | None) -> dict | None:
    """``gain`` (``mean_gain``'s) with the paper's mean of Table 8's gains over the same tasks
    (``paper_mean_gain``), the largest mean gain the ceilings allow, and ``summary_verdict``'s word."""
    if gain is None:
        return None
    paper = float(np.mean([claimed_gain(CELLS[t]) for t in gain["tasks"]]))
    most = largest_mean_gain(gain["per_iqm"], {t: CELLS[t].ceiling for t in gain["tasks"]})
    verdict = summary_verdict(gain["ci"], paper, most)
    bound = most if math.isfinite(most) else None  # None: a task without a ceiling leaves no bound
    return {**gain, "paper_mean_gain": paper, "largest_possible": bound, "verdict": verdict}


def weight_scale(base: dict, check: dict, metric: str = "last5_return") -> dict | None:
    """Section 8's pre-registered weight-scale check: ``check`` is ``base``'s cell run again with
    Adam eps = 1e-8 on the same seeds. Per scheme run in both, the shift of the IQM of ``metric``
    and the larger of the two 95% CIs' half-widths, ``(hi - lo) / 2``; the scheme *moved* if the
    shift is larger. The scale matters if every scheme moved, the design's words: "if PER's and
    Imp-PER's ``last5_return`` IQMs move by more than their CIs' half-widths" (the code first read
    "either", issue #48). A difference between schemes then carries the caveat."""
    rows = {name: cell["metrics"].get(metric, {}) for name, cell in (("base", base), ("check", check))}
    schemes = [s for s in rows["check"] if not s.startswith("p_") and s in rows["base"]]
    if not schemes:
        return None
    out: dict = {"metric": metric, "schemes": {}}
    for scheme in schemes:
        seeds = [sorted(int(r["seed"]) for r in cell["runs"][scheme]) for cell in (base, check)]
        if seeds[0] != seeds[1]:
            raise ValueError(f"weight-scale check: {scheme}'s seeds differ, {seeds[0]} against {seeds[1]}")
        before, after = rows["base"][scheme], rows["check"][scheme]
        half = max((r["ci"][1] - r["ci"][0]) / 2 for r in (before, after))
        shift = after["iqm"] - before["iqm"]
        out["schemes"][scheme] = {
            "iqm_eps_1e-4": before["iqm"],
            "iqm_eps_1e-8": after["iqm"],
            "shift": shift,
            "half_width": half,
            "moved": bool(abs(shift) > half),
            "seeds": seeds[1],
        }
    out["scale_matters"] = all(row["moved"] for row in out["schemes"].values())
    return out


def finished_runs(folder: Path) -> list[Run]:
    """The runs under a cell's folder that finished (wrote ``done.json``)."""
    return [r for r in find_runs(folder) if (r.path / "done.json").exists()]


def scheme_of(run: Run) -> str:
    """A run's scheme: its folder's name without ``_s<seed>`` (``per_rank_exact_s3``), which names
    a variant where ``replay.name`` names only the replay config it overrides."""
    scheme, seed = run.path.name.rsplit("_s", 1)
    if seed != str(run.get("seed")):
        raise SystemExit(f"{run.path}: the folder's seed is not the run's seed={run.get('seed')}")
    return scheme


def by_scheme(runs: list[Run]) -> dict[str, list[Run]]:
    """The runs by scheme (:func:`scheme_of`), in ``ALL_REPLAYS``' order; a scheme not in it is
    refused, not left out of the report."""
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(scheme_of(run), []).append(run)
    unknown = sorted(set(groups) - set(ALL_REPLAYS))
    if unknown:
        raise SystemExit(
            f"runs of {', '.join(unknown)} ({groups[unknown[0]][0].path}) are not among the "
            f"study's schemes {ALL_REPLAYS}: add the scheme to ALL_REPLAYS or move the runs out"
        )
    return {scheme: groups[scheme] for scheme in ALL_REPLAYS if scheme in groups}


def report(args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = {"environment": environment(), "command": " ".join(["python", *sys.argv]), "cells": {}}
    done = {  # a cell's finished runs; a cell with none yet is left out
        name: finished_runs(args.runs_dir / name) for name in args.cells if (args.runs_dir / name).exists()
    }
    for name in (name for name in args.cells if not done.get(name)):
        print(f"{name}: no finished run under {args.runs_dir}, left out of the report", file=sys.stderr)
    done = {name: finished for name, finished in done.items() if finished}
    if not done:
        raise SystemExit(f"no finished run of {', '.join(args.cells)} under {args.runs_dir}")
    fig, axes = plt.subplots(1, len(done), figsize=(4.6 * len(done), 3.8), squeeze=False)
    for ax, (name, finished) in zip(axes[0], done.items(), strict=True):
        groups = by_scheme(finished)
        results["cells"][name] = summarize_cell(CELLS[name], groups, args.reps)
        run_seconds = sum(json.loads((r.path / "done.json").read_text())["wall_seconds"] for r in finished)
        results["cells"][name]["run_hours"] = run_seconds / 3600
        curves = {scheme: curves_on_grid(runs, "eval/return") for scheme, runs in groups.items()}
        plot_iqm_curves(ax, curves, reps=args.reps, colors=COLORS)
        ax.axhline(CELLS[name].threshold, color="grey", ls=":", lw=1)
        ax.set_title(f"{finished[0].get('env.name')} ({finished[0].get('algo.name')})")
        ax.set_xlabel("frames")
    table8 = {
        name: cell for name, cell in results["cells"].items() if CELLS[name].verdict_metric == "last5_return"
    }
    table8.pop("table8_inverted_pendulum_eps8", None)  # the weight-scale check is not a Table 8 task
    if table8:  # issue #34: the paper's "+51%" summary, on its metric and on the primary one
        results["mean_gain"] = [
            against_paper(mean_gain(table8, m, args.reps)) for m in ("best_return", "last5_return")
        ]
    if args.gain_also and not table8:
        raise SystemExit("--gain-also adds to the Table 8 cells' mean gain: name one in --cells")
    if args.gain_also:  # section 8's second line: earlier studies' cells added
        earlier = {}
        for folder in args.gain_also:
            cell = CELLS[folder.name]
            runs = by_scheme(finished_runs(folder))
            if not {"per", "impper"} <= set(runs):
                raise SystemExit(f"--gain-also {folder}: no finished per and impper runs there")
            earlier[folder.name] = {"runs": {s: [run_metrics(r, cell) for r in g] for s, g in runs.items()}}
        results["mean_gain_with_earlier"] = [
            against_paper(mean_gain({**table8, **earlier}, m, args.reps))
            for m in ("best_return", "last5_return")
        ]
    cells = results["cells"]
    if {"table8_inverted_pendulum", "table8_inverted_pendulum_eps8"} <= set(cells):
        results["weight_scale"] = weight_scale(
            cells["table8_inverted_pendulum"], cells["table8_inverted_pendulum_eps8"]
        )
    axes[0, 0].set_ylabel("greedy return (IQM, 95% CI)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out.with_suffix(".png"), dpi=110)
    args.out.write_text(json.dumps(results, indent=1))
    print(markdown_tables(results))


def markdown_tables(results: dict) -> str:
    lines = []
    for name, cell in results["cells"].items():
        metrics = cell["metrics"]
        lines += [
            f"**{name}** (threshold {cell['threshold']:g}, budget {cell['budget_frames']:.0f} frames)",
            "",
        ]
        pairs = [key for key in next(iter(metrics.values())) if key.startswith("p_")]
        names = [key[2:].replace("_better_than_", " > ") for key in pairs]
        lines += ["| metric | " + " | ".join([*cell["reached"], *(f"P({n})" for n in names)]) + " |"]
        lines += ["|---" * (len(cell["reached"]) + len(pairs) + 1) + "|"]
        paper = cell.get("paper_best_score") or {}
        for metric, row in metrics.items():
            cells = [
                f"{row[k]['iqm']:.4g} [{row[k]['ci'][0]:.4g}, {row[k]['ci'][1]:.4g}]"
                + (f" (paper: {paper[k]:g})" if metric == "best_return" and k in paper else "")
                for k in cell["reached"]
            ]
            cells += [f"{row[p]['p']:.2f} [{row[p]['ci'][0]:.2f}, {row[p]['ci'][1]:.2f}]" for p in pairs]
            lines.append(f"| {metric} | " + " | ".join(cells) + " |")
        for replay, stale in cell.get("staleness", {}).items():
            lines.append("")
            lines.append(
                f"Staleness ({replay}, median over runs of the mean over sweeps): "
                + ", ".join(f"{k} {v:.3g}" for k, v in stale.items())
            )
        if paper:
            listed = ", ".join(f"{k} {v:g}" for k, v in paper.items())
            lines += ["", f"The paper's best scores (Table 8, beside ours in the best_return row): {listed}."]
        for key, name in (("verdict", "Verdict"), ("verdict_best_return", "Verdict on the paper's metric")):
            if cell.get(key):
                lines += ["", f"{name}: " + "; ".join(f"{k}: {v}" for k, v in cell[key].items()) + "."]
        if cell.get("laber_verdict"):
            lines += ["", "Section 9j's rule: " + laber_words(cell["laber_verdict"]) + "."]
        reached = ", ".join(f"{k} {100 * v:.0f}%" for k, v in cell["reached"].items())
        runs = ", ".join(f"{k} {metrics['final_return'][k]['runs']}" for k in cell["reached"])
        hours = f" ({cell['run_hours']:.1f} run-hours)" if "run_hours" in cell else ""
        lines += ["", f"Seeds that reached the threshold: {reached}. Runs: {runs}{hours}.", ""]
    for gain in [*(results.get("mean_gain") or []), *(results.get("mean_gain_with_earlier") or [])]:
        lines.append(
            f"Mean gain of Imp-PER over PER on {gain['metric']} over {', '.join(gain['tasks'])}: "
            f"{100 * gain['mean_gain']:+.1f}% [{100 * gain['ci'][0]:+.1f}%, {100 * gain['ci'][1]:+.1f}%]; "
            f"the paper's over the same tasks {100 * gain['paper_mean_gain']:+.1f}%"
            + (
                f", at most {100 * gain['largest_possible']:+.1f}% with Imp-PER at the ceilings"
                if gain["largest_possible"] is not None
                else ""
            )
            + f": {gain['verdict']}."
        )
    scale = results.get("weight_scale")
    if scale:
        moved = "; ".join(
            f"{scheme} {row['iqm_eps_1e-4']:.4g} -> {row['iqm_eps_1e-8']:.4g} (shift {row['shift']:+.4g}, "
            f"half-width {row['half_width']:.4g}: {'moved' if row['moved'] else 'within'})"
            for scheme, row in scale["schemes"].items()
        )
        lines.append(
            f"Weight-scale check on {scale['metric']}, Adam eps 1e-4 -> 1e-8: {moved}. "
            + ("The scale matters." if scale["scale_matters"] else "The scale does not matter here.")
        )
    return "\n".join(lines)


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
    sub.choices["run"].add_argument(
        "--replays", nargs="+", choices=ALL_REPLAYS, help="instead of each cell's own list (e.g. the oracle)"
    )
    sub.choices["report"].add_argument(
        "--out", type=Path, default=ROOT / "results" / "data_utilization" / "data_utilization.json"
    )
    sub.choices["report"].add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    sub.choices["report"].add_argument(
        "--gain-also",
        nargs="+",
        type=Path,
        default=[],
        metavar="CELL_FOLDER",
        help="earlier studies' cells (a folder named after its cell), added to a second mean-gain line",
    )
    args = parser.parse_args()
    for folder in getattr(args, "gain_also", []):
        if folder.name not in CELLS or not folder.is_dir():
            parser.error(f"--gain-also {folder}: not a folder named after a cell of {sorted(CELLS)}")
    args.func(args)


if __name__ == "__main__":
    main()
