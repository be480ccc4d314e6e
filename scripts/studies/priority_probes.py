"""Prediction accuracy (paper Table 3, Fig. 4, Fig. 10) and importance weights / loss estimates
(Fig. 6, Fig. 7), measured by probing real Imp-PER training runs.

Every ``probe_every`` gradient steps the probe sweeps the whole memory with the current network
(the exact fresh priorities :math:`f_i = (|\\delta_i| + \\epsilon)^\\alpha`, :math:`Z = \\sum_i f_i`,
real probabilities :math:`q_i = f_i / Z`) and compares them with what Imp-PER used at that step:

* sum: :math:`|\\tilde Z - Z| / Z`; min: :math:`|\\widetilde{\\min q} - \\min q| / \\min q`;
* per item, over ``draws`` items drawn from the stored distribution :math:`p`:
  :math:`|\\hat q_j - q_j| / q_j` with Imp-PER's :math:`\\hat q_j = f_j / \\tilde Z` (its numerator is
  exact, so this equals :math:`|Z / \\tilde Z - 1|`), and, for contrast, PER's stale
  :math:`|p_j - q_j| / q_j`;
* weights :math:`w_j = \\hat q_j / p_j` of the drawn items (Fig. 6);
* batch-loss estimates (Fig. 7): the target is the loss under the real distribution
  :math:`y = \\sum_i q_i \\ell_i` with :math:`\\ell_i = \\delta_i^2`; each of ``batches`` batches of
  size B gives :math:`\\hat y` from uniform draws (mean :math:`\\ell`), stored-priority draws (mean
  :math:`\\ell`), and stored-priority draws corrected by :math:`w` (mean :math:`w\\ell`), without
  and with truncation at :math:`\\sqrt B`; the probe records each estimator's MAPE.

The probe draws with its own generator and only reads the buffer, so training is unchanged.
DQN probes every 230 steps, off the hard target update's 250-step period: right after a target
update the fresh TD errors jump, and probing only there would be a biased sample. Training is split
into three equal stages (Table 3). Each task runs once per feature form
(``timestamp``, ``age``) and per ``--sweep-fractions`` value :math:`f` (the schedule's
``sweep_fraction``: Imp-PER's own sweeps evaluate a random :math:`f` of each fragment; the probe
always sweeps everything, so the errors are against the exact values); a finished run (its JSON)
is not redone. The third table compares the sum's MAPE over all probes at each :math:`f` with
:math:`f = 1`.

    python scripts/studies/priority_probes.py                         # cartpole, inverted_pendulum, pong
    python scripts/studies/priority_probes.py --tasks cartpole --features timestamp
    python scripts/studies/priority_probes.py --features timestamp --sweep-fractions 1 0.3 0.1
    python scripts/studies/priority_probes.py --report-only
"""

from __future__ import annotations

import argparse
import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import torch
from probing import train_probed

from torchrl_impper.analysis import environment
from torchrl_impper.replay import sweep_td_error
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
TASKS = {
    "cartpole": (["env=cartpole", "collector.total_frames=15000", "algo.eps_frames=5000"], 230),
    "inverted_pendulum": (
        ["experiment=small_ddpg", "env=inverted_pendulum", "collector.total_frames=10000"],
        250,
    ),
    "pong": (  # the Nature-CNN costs ~0.3 s per step on this CPU: a short run on a 5,000-frame memory
        [
            "env=pong",
            "collector.total_frames=10000",
            "collector.frames_per_batch=4",
            "collector.updates_per_batch=1",
            "collector.init_random_frames=4000",
            "algo.lr=1e-4",
            "algo.eps_frames=10000",
            "replay.capacity=5000",
            "replay.refit_every=500",
            "replay.predict_every=50",
        ],
        115,
    ),
}
ESTIMATORS = ("uniform", "stored", "importance", "importance_truncated")
ERRORS = ("sum_ape", "min_q_ape", "q_ape_impper", "q_ape_stored")


def probe(trainer: Run, rng: np.random.Generator, draws: int, batches: int) -> dict:
    """One probe of the current state against the exact fresh priorities (see module doc)."""
    replay, sampler = trainer.replay, trainer.replay.sampler
    td = sweep_td_error(replay, trainer.agent.loss.td_error, device=trainer.device).double().numpy()
    fresh = (td + sampler.eps) ** sampler.alpha
    exact_sum, q = fresh.sum(), fresh / fresh.sum()
    state = sampler.diagnostics()
    predicted_sum, predicted_min_q = state["predicted_sum"], state["min_q"]
    stored = sampler.stored_priorities()
    p = stored / stored.sum()
    drawn = rng.choice(len(p), size=draws, p=p)
    q_hat = fresh / predicted_sum
    weights = q_hat[drawn] / p[drawn]
    loss, target = td**2, float(np.sum(q * td**2))
    batch, n = trainer.cfg.replay.batch_size, len(p)
    estimates = {name: np.empty(batches) for name in ESTIMATORS}
    for b in range(batches):
        uniform = rng.integers(0, n, size=batch)
        idx = rng.choice(n, size=batch, p=p)
        w = q_hat[idx] / p[idx]
        estimates["uniform"][b] = loss[uniform].mean()
        estimates["stored"][b] = loss[idx].mean()
        estimates["importance"][b] = (w * loss[idx]).mean()
        estimates["importance_truncated"][b] = (np.clip(w, 0.0, math.sqrt(batch)) * loss[idx]).mean()
    coef = sampler.model_coefficients
    model_sum = (
        float(coef @ np.array([state["stored_sum"], state["feature_sum"], state["size"]]))
        if coef is not None
        else float("nan")
    )
    return {
        "update": trainer.counters.updates,
        "frames": trainer.counters.frames,
        "exact_sum": float(exact_sum),
        "predicted_sum": predicted_sum,
        "model_sum": model_sum,
        "stored_sum": float(stored.sum()),
        "sum_ape": abs(predicted_sum - exact_sum) / exact_sum,
        "min_q_ape": abs(predicted_min_q - q.min()) / q.min(),
        "q_ape_impper": float(np.mean(np.abs(q_hat[drawn] - q[drawn]) / q[drawn])),
        "q_ape_stored": float(np.mean(np.abs(p[drawn] - q[drawn]) / q[drawn])),
        "weights": weights.astype(np.float32).tolist(),
        "loss_target": target,
        "loss_ape": {k: float(np.mean(np.abs(v - target) / target)) for k, v in estimates.items()},
        "fallback": state["fallback"],
    }


def run_task(
    task: str, feature: str, fraction: float, seed: int, args: argparse.Namespace, out: Path
) -> dict:
    overrides, probe_every = TASKS[task]
    overrides = [
        *overrides,
        "replay=impper",
        f"replay.sampler.feature={feature}",
        f"replay.schedule.sweep_fraction={fraction}",
        f"seed={seed}",
        *args.extra,
    ]
    overrides += [
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
        "progress=false",
        "compile.compile=false",
    ]
    cfg, result, records = train_probed(
        overrides,
        args.probe_every or probe_every,
        partial(probe, draws=args.draws, batches=args.batches),
        label=f"{task} {feature}",
    )
    record = {
        "task": task,
        "feature": feature,
        "sweep_fraction": fraction,
        "seed": seed,
        "overrides": overrides,
        "probe_every": probe_every,
        "batch_size": cfg.replay.batch_size,
        "final_eval_return": result["eval_return"],
        "probes": records,
    }
    out.write_text(json.dumps(record))
    return record


def stage_table(records: list[dict]) -> dict[str, list[float]]:
    """Mean of each error over the probes of each third of training (Table 3), in percent."""
    last = max(r["update"] for r in records)
    rows = [
        {
            "update": r["update"],
            **{k: r[k] for k in ERRORS},
            **{f"loss_ape_{k}": v for k, v in r["loss_ape"].items()},
        }
        for r in records
    ]
    stages = [[r for r in rows if s * last / 3 < r["update"] <= (s + 1) * last / 3] for s in range(3)]
    return {
        key: [100 * float(np.mean([r[key] for r in stage])) for stage in stages]
        for key in rows[0]
        if key != "update"
    }


def report(results_dir: Path, out_json: Path) -> dict:
    runs = [json.loads(p.read_text()) for p in sorted(results_dir.glob("*.json"))]
    summary = {"environment": environment(), "runs": []}
    for run in runs:
        weights = np.concatenate([np.asarray(r["weights"]) for r in run["probes"]])
        summary["runs"].append(
            {
                "task": run["task"],
                "feature": run["feature"],
                "sweep_fraction": run.get("sweep_fraction", 1.0),  # runs from before the option: 1
                "seed": run["seed"],
                "overrides": run["overrides"],
                "probes": len(run["probes"]),
                "final_eval_return": run["final_eval_return"],
                "stages_percent": stage_table(run["probes"]),
                "sum_mape_percent": 100 * float(np.mean([r["sum_ape"] for r in run["probes"]])),
                "weights": {
                    "median": float(np.median(weights)),
                    "fraction_above_10": float(np.mean(weights > 10)),
                    "fraction_above_sqrt_batch": float(np.mean(weights > math.sqrt(run["batch_size"]))),
                    "max": float(weights.max()),
                },
            }
        )
    out_json.write_text(json.dumps(summary, indent=1))
    plot(runs, out_json.with_suffix(""))
    return summary


def plot(runs: list[dict], prefix: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r["task"] for r in runs})
    fig, axes = plt.subplots(3, len(tasks), figsize=(4.5 * len(tasks), 10), squeeze=False)
    for col, task in enumerate(tasks):
        for run in (r for r in runs if r["task"] == task):
            probes = run["probes"]
            updates = [r["update"] for r in probes]
            if run["feature"] == "timestamp":
                ax = axes[0, col]
                ax.plot(updates, [r["exact_sum"] for r in probes], label="exact Z (sweep)", color="coral")
                ax.plot(updates, [r["predicted_sum"] for r in probes], label="Imp-PER Z~ (smoothed)")
                ax.plot(updates, [r["stored_sum"] for r in probes], label="stored sum x1", ls=":")
                ax.set_title(f"{task}: sum of fresh priorities")
                ax.legend(fontsize="small")
                weights = np.concatenate([np.asarray(r["weights"]) for r in probes])
                ax = axes[2, col]
                ax.hist(np.clip(weights, 0, 20), bins=80, density=True)
                ax.set_yscale("log")
                ax.set_title(f"{task}: w = q/p (clipped at 20 for display)")
            axes[1, col].plot(
                updates, [100 * r["sum_ape"] for r in probes], label=f"sum APE, {run['feature']}"
            )
        axes[1, col].set_yscale("log")
        axes[1, col].set_title(f"{task}: error of Z~ (%)")
        axes[1, col].legend(fontsize="small")
        axes[1, col].set_xlabel("gradient steps")
    fig.tight_layout()
    fig.savefig(f"{prefix}_prediction.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.6), squeeze=False)
    for col, task in enumerate(tasks):
        run = next((r for r in runs if r["task"] == task and r["feature"] == "timestamp"), None)
        if run is None:
            continue
        updates = [r["update"] for r in run["probes"]]
        for name in ESTIMATORS:
            axes[0, col].plot(updates, [100 * r["loss_ape"][name] for r in run["probes"]], label=name)
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(f"{task}: MAPE of the batch loss (%)")
        axes[0, col].set_xlabel("gradient steps")
        axes[0, col].legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(f"{prefix}_loss_estimate.png", dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--features", nargs="+", default=["timestamp", "age"], choices=["timestamp", "age"])
    parser.add_argument(
        "--sweep-fractions",
        nargs="+",
        type=float,
        default=[1.0],
        help="replay.schedule.sweep_fraction values",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--draws", type=int, default=2000, help="items drawn per probe (paper: 2000)")
    parser.add_argument("--batches", type=int, default=1000, help="batches per loss estimate (paper: 1000)")
    parser.add_argument("--results-dir", type=Path, default=ROOT / "runs" / "priority_probes")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "priority_probes" / "priority_probes.json"
    )
    parser.add_argument("--probe-every", type=int, default=None, help="gradient steps between probes")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides (e.g. a shorter run)")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    args.results_dir.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        torch.set_num_threads(1)
        for task in args.tasks:
            for feature in args.features:
                for fraction in args.sweep_fractions:
                    out = args.results_dir / run_name(task, feature, fraction, args.seed)
                    if not out.exists():
                        record = run_task(task, feature, fraction, args.seed, args, out)
                        print(f"{task} {feature} f={fraction:g}: {len(record['probes'])} probes", flush=True)
    print(markdown_tables(report(args.results_dir, args.out)))


def run_name(task: str, feature: str, fraction: float, seed: int) -> str:
    """The run's results file; f = 1 keeps the name runs had before ``sweep_fraction`` existed."""
    tag = "" if fraction == 1 else f"_f{fraction:g}"
    return f"{task}_{feature}{tag}_s{seed}.json"


def markdown_tables(summary: dict) -> str:
    """The two tables of docs/results.md: prediction errors and batch-loss errors by stage (%)."""

    def stages(values: list[float]) -> str:
        return " / ".join(f"{v:.3g}" for v in values)

    lines = [
        "| task | feature | f | probes | sum Z~ | min q | q_j (Imp-PER) | q_j from stored p_j |",
        "|---|---|---:|---:|---|---|---|---|",
    ]
    for run in summary["runs"]:
        st = run["stages_percent"]
        lines.append(
            f"| {run['task']} | {run['feature']} | {run['sweep_fraction']:g} | {run['probes']} | "
            f"{stages(st['sum_ape'])} | {stages(st['min_q_ape'])} | {stages(st['q_ape_impper'])} | "
            f"{stages(st['q_ape_stored'])} |"
        )
    lines += ["", "| task | feature | f | " + " | ".join(ESTIMATORS) + " | w > sqrt(B) | w > 10 | median w |"]
    lines += ["|---" * (len(ESTIMATORS) + 6) + "|"]
    for run in summary["runs"]:
        st, w = run["stages_percent"], run["weights"]
        errors = " | ".join(stages(st[f"loss_ape_{name}"]) for name in ESTIMATORS)
        lines.append(
            f"| {run['task']} | {run['feature']} | {run['sweep_fraction']:g} | {errors} | "
            f"{100 * w['fraction_above_sqrt_batch']:.2f}% | {100 * w['fraction_above_10']:.2f}% | "
            f"{w['median']:.3f} |"
        )
    exact = {
        (r["task"], r["feature"], r["seed"]): r["sum_mape_percent"]
        for r in summary["runs"]
        if r["sweep_fraction"] == 1
    }
    lines += [
        "",
        "| task | feature | f | sum Z~ MAPE, all probes (%) | minus f = 1 (points) |",
        "|---|---|---:|---:|---:|",
    ]
    for run in sorted(summary["runs"], key=lambda r: (r["task"], r["feature"], -r["sweep_fraction"])):
        base = exact.get((run["task"], run["feature"], run["seed"]))
        delta = "" if base is None else f"{run['sum_mape_percent'] - base:+.2f}"
        lines.append(
            f"| {run['task']} | {run['feature']} | {run['sweep_fraction']:g} | "
            f"{run['sum_mape_percent']:.2f} | {delta} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
