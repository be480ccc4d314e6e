"""Blind Cliffwalk, the positive control of issue #12: updates until Q is learnt, per replay scheme.

Schaul et al. (2016, section 3.1, Fig. 1): a chain of ``n`` states, a memory holding every
transition of the ``2^n`` action sequences (``2^(n+1) - 2`` items), a linear Q on the one-hot
state. Uniform replay needs exponentially many updates in ``n``; prioritisation fewer.

Each run is the project's own trainer step (``Run.train_step``: schedule -> sample ->
DQN loss with the scheme's correction -> Adam -> target update -> priority update) on parts built
by ``trainers.build`` from the Hydra config
``env=blind_cliffwalk env.n=<n> replay=<scheme> experiment=blind_cliffwalk seed=<s>``, with the
memory filled once by ``blind_cliffwalk_memory(n, seed=s)`` instead of a collector. Every
``--check-every`` updates it measures the mean squared error of Q over the ``2n`` state-action
pairs against ``Q*``; a run ends when that falls below ``--threshold`` x mean(Q*^2) (the
calibration in issue #12: 0.1%), or at ``--max-updates`` (then it is censored at that count).

The results file keeps every run and is rewritten after each one, so the study resumes where it
stopped: a (scheme, n, seed) already in it is not run again. The summary (bootstrap CIs) is
written at the end; ``--seeds`` with no new work only rewrites it.

    python scripts/studies/cliffwalk_study.py --n 6 8 10 12 --seeds 0 1 2 3 4 5 6 7 8 9
    python scripts/studies/cliffwalk_study.py --schemes uniform per per_rank impper_rank oracle_rank \
        --out results/rank_study/cliffwalk.json          # issue #36
    python scripts/studies/cliffwalk_study.py --schemes per_rank per_rank_exact oracle_rank \
        --reuse results/rank_study/cliffwalk.json --out results/cliffwalk_study/exact_order.json  # #49

A scheme of ``VARIANTS`` is a replay config with overrides (``per_rank_exact``: ``per_rank``
re-sorted after every update). ``--reuse FILE`` copies the runs of the asked schemes, n's and seeds
that ``FILE`` holds (another study's results file) into this one, with their source, instead of
running them again.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_impper.analysis import environment
from torchrl_impper.analysis.stats import gap_split, half_the_gap, iqm_with_ci, probability_of_improvement
from torchrl_impper.analysis.variants import VARIANTS, replay_overrides
from torchrl_impper.envs import blind_cliffwalk_memory, blind_cliffwalk_q_star
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
SCHEMES = ("uniform", "per", "oracle", "impper", "impper_sn", "laber")
RANK_SCHEMES = ("per_rank", "impper_rank", "oracle_rank", "laber_rank")  # issues #36, #49 (results.md 9)
# (a, b): the summary gives P(a needs fewer updates than b) where both ran, besides P(a < per)
PAIRS = (
    ("impper_rank", "per_rank"),
    ("oracle_rank", "per_rank"),
    ("per_rank_exact", "per_rank"),
    ("oracle_rank", "per_rank_exact"),
    ("per_rank", "uniform"),
    ("laber_rank", "per_rank"),
    ("laber_rank", "per_rank_exact"),
    ("laber_rank", "laber_rank_nowrite"),
    ("laber_rank_nowrite", "per_rank"),
    ("oracle_rank", "laber_rank"),
    ("per_rank_schaul", "per_rank"),
    ("oracle_rank", "per_rank_schaul"),
)


def config(scheme: str, n: int, seed: int, extra: list[str]):
    replay, *variant = replay_overrides(scheme)
    overrides = [
        "env=blind_cliffwalk",
        f"env.n={n}",
        replay,
        "experiment=blind_cliffwalk",
        f"seed={seed}",
        f"algo.gamma={1 - 1 / n}",  # the paper's discount (appendix B.1)
        f"replay.capacity={2 ** (n + 1) - 2}",
        *variant,
        *extra,
    ]
    return compose_job(overrides), overrides


def one_run(scheme: str, n: int, seed: int, args: argparse.Namespace) -> dict:
    cfg, overrides = config(scheme, n, seed, args.extra)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Run(cfg, Path(run_dir))
        try:
            trainer.replay.extend(blind_cliffwalk_memory(n, seed=seed))
            q_star = blind_cliffwalk_q_star(n, cfg.algo.gamma)
            states = TensorDict(observation=torch.eye(n), batch_size=[n])
            target = args.threshold * float((q_star**2).mean())
            errors, start, reached = [], time.perf_counter(), None
            for update in range(1, args.max_updates + 1):
                trainer.train_step()
                if update % args.check_every == 0:
                    with torch.no_grad():
                        q = trainer.agent.greedy_policy(states.clone())["action_value"]
                    mse = float(((q - q_star) ** 2).mean())
                    errors.append(mse)
                    if mse < target:
                        reached = update
                        break
            seconds = time.perf_counter() - start
        finally:
            trainer.close()
    return {
        "scheme": scheme,
        "n": n,
        "seed": seed,
        "updates": reached if reached is not None else args.max_updates,
        "censored": reached is None,
        "seconds": seconds,
        "final_mse_over_target": errors[-1] / target,
        "overrides": overrides,
    }


def summary(runs: list[dict]) -> dict:
    """Per n: each scheme's median and IQM (95% stratified-bootstrap CI) of log2(updates), and
    P(scheme needs fewer updates than PER)."""
    out = {}
    for n in sorted({r["n"] for r in runs}):
        cells = {}
        for scheme in (*SCHEMES, *RANK_SCHEMES, *VARIANTS):
            updates = [r["updates"] for r in runs if r["n"] == n and r["scheme"] == scheme]
            if updates:
                cells[scheme] = np.log2(np.asarray(updates, dtype=float))[:, None]
        stats = iqm_with_ci(cells)
        row = {}
        for scheme, logs in cells.items():
            censored = sum(r["censored"] for r in runs if r["n"] == n and r["scheme"] == scheme)
            row[scheme] = {
                "median_updates": float(np.median(2**logs)),
                "iqm_log2_updates": stats[scheme]["iqm"],
                "ci_log2_updates": stats[scheme]["ci"],
                "runs": len(logs),
                "censored": censored,
            }
            if "per" in cells and scheme != "per":  # fewer updates is better: P(-X > -Y)
                row[scheme]["p_fewer_updates_than_per"] = probability_of_improvement(-logs, -cells["per"])
        for a, b in PAIRS:
            if {a, b} <= set(cells):
                row[a][f"p_fewer_updates_than_{b}"] = probability_of_improvement(-cells[a], -cells[b])
        if {"uniform", "per", "oracle"} <= set(cells):
            row["oracle_per_gap_log2"] = stats["per"]["iqm"] - stats["oracle"]["iqm"]
        if {"per_rank", "impper_rank"} <= set(cells):
            row["rank_verdict"] = rank_verdict(row)
        if {"per_rank", "per_rank_exact", "oracle_rank"} <= set(cells):
            row["gap_split"] = gap_split(cells["per_rank"], cells["per_rank_exact"], cells["oracle_rank"])
            row["exact_order_verdict"] = exact_order_verdict(row)
        for scheme in ("laber_rank", "laber_rank_nowrite"):
            if {"per_rank", scheme, "oracle_rank"} <= set(cells):
                row[f"gap_split_{scheme}"] = gap_split(cells["per_rank"], cells[scheme], cells["oracle_rank"])
        if {"per_rank", "per_rank_exact", "oracle_rank", "laber_rank", "laber_rank_nowrite"} <= set(cells):
            row["laber_rank_verdict"] = laber_rank_verdict(row)
        if {"per_rank", "per_rank_schaul", "oracle_rank"} <= set(cells):
            row["schaul_verdict"] = schaul_verdict(row)
        out[str(n)] = row
    return out


def rank_verdict(row: dict) -> dict[str, str]:
    """docs/results.md section 9c's rule (issue #20's), fewer updates being better: the correction
    helps if ``impper_rank``'s IQM of log2(updates) is below ``per_rank``'s and the 95% CI of
    P(impper_rank needs fewer updates than per_rank) lies above 0.5; there was something to
    correct if the CI of the same probability for ``oracle_rank`` lies above 0.5."""
    impper, per = row["impper_rank"], row["per_rank"]
    helps = impper["iqm_log2_updates"] < per["iqm_log2_updates"] and (
        impper["p_fewer_updates_than_per_rank"]["ci"][0] > 0.5
    )
    out = {"correction": "helps" if helps else "does not help"}
    if "oracle_rank" in row:
        fresh = row["oracle_rank"]["p_fewer_updates_than_per_rank"]["ci"][0] > 0.5
        out["oracle"] = "beats per_rank" if fresh else "does not beat per_rank: nothing was there to correct"
    return out


def beats(row: dict, a: str, b: str) -> bool:
    """9c's rule: ``a``'s IQM of log2(updates) below ``b``'s and the CI of P(a needs fewer updates
    than b) above 0.5."""
    return row[a]["iqm_log2_updates"] < row[b]["iqm_log2_updates"] and (
        row[a][f"p_fewer_updates_than_{b}"]["ci"][0] > 0.5
    )


def exact_order_verdict(row: dict) -> dict[str, str]:
    """docs/results.md section 9f's rule (issue #49, written before the runs), per n:

    1. half the gap: "closes at least half" if the CI of ``D`` lies above 0, "closes less than
       half" if below 0, else "half: not detected";
    2. "exact order beats lazy" if ``per_rank_exact``'s IQM is below ``per_rank``'s and the CI of
       P(per_rank_exact needs fewer updates than per_rank) lies above 0.5 (9c's rule), else
       "not detected";
    3. "the oracle still beats exact order" if the CI of P(oracle_rank needs fewer updates than
       per_rank_exact) lies above 0.5, else "not detected"."""
    left = row["oracle_rank"]["p_fewer_updates_than_per_rank_exact"]["ci"][0] > 0.5
    return {
        "half_the_gap": half_the_gap(row["gap_split"]),
        "exact_vs_lazy": "exact order beats lazy"
        if beats(row, "per_rank_exact", "per_rank")
        else "not detected",
        "stale_errors": "the oracle still beats exact order" if left else "not detected",
    }


def laber_rank_verdict(row: dict) -> dict[str, str]:
    """docs/results.md section 9h's rule (issue #49 step 3, written before the runs), per n:

    1. half the gap, for ``laber_rank`` (the primary) and ``laber_rank_nowrite``: 9f's rule 1 on
       ``G = I(per_rank) - I(oracle_rank)`` and ``E = I(per_rank) - I(scheme)``;
    2. "beats per_rank", "beats exact order" (``per_rank_exact``) and "the refresh helps"
       (``laber_rank`` against ``laber_rank_nowrite``), each by 9c's rule, else "not detected";
    3. "the oracle still beats laber_rank" if the CI of P(oracle_rank needs fewer updates than
       laber_rank) lies above 0.5, else "not detected"."""
    left = row["oracle_rank"]["p_fewer_updates_than_laber_rank"]["ci"][0] > 0.5
    return {
        "half_the_gap": half_the_gap(row["gap_split_laber_rank"]),
        "half_the_gap_nowrite": half_the_gap(row["gap_split_laber_rank_nowrite"]),
        "vs_per_rank": "beats per_rank" if beats(row, "laber_rank", "per_rank") else "not detected",
        "vs_exact_order": "beats exact order"
        if beats(row, "laber_rank", "per_rank_exact")
        else "not detected",
        "refresh": "the refresh helps" if beats(row, "laber_rank", "laber_rank_nowrite") else "not detected",
        "oracle": "the oracle still beats laber_rank" if left else "not detected",
    }


def schaul_verdict(row: dict) -> dict[str, str]:
    """Section 9h's rule for ``per_rank_schaul`` (alpha 0.7, beta 0.5) against ``per_rank`` (0.6,
    0.4), per n, by 9c's rule both ways; and whether the oracle (at 0.6, 0.4) still beats it."""
    if beats(row, "per_rank_schaul", "per_rank"):
        settings = "Schaul et al.'s settings need fewer updates"
    elif row["per_rank"]["iqm_log2_updates"] < row["per_rank_schaul"]["iqm_log2_updates"] and (
        row["per_rank_schaul"]["p_fewer_updates_than_per_rank"]["ci"][1] < 0.5
    ):
        settings = "Schaul et al.'s settings need more updates"
    else:
        settings = "no difference detected"
    left = row["oracle_rank"]["p_fewer_updates_than_per_rank_schaul"]["ci"][0] > 0.5
    return {"settings": settings, "oracle": "the oracle still beats it" if left else "not detected"}


def reuse(results: dict, source: Path, schemes, ns, seeds) -> int:
    """Copies ``source``'s runs of ``schemes`` x ``ns`` x ``seeds`` that ``results`` lacks, each
    with ``reused_from`` (the file and the commit its environment names); returns how many."""
    other = json.loads(source.read_text())
    done = {(r["scheme"], r["n"], r["seed"]) for r in results["runs"]}
    origin = {
        "file": str(source.resolve().relative_to(ROOT))
        if source.resolve().is_relative_to(ROOT)
        else str(source),
        "commit": other.get("environment", {}).get("commit"),
    }
    copied = 0
    for run in other["runs"]:
        key = (run["scheme"], run["n"], run["seed"])
        if run["scheme"] in schemes and run["n"] in ns and run["seed"] in seeds and key not in done:
            results["runs"].append({**run, "reused_from": origin})
            done.add(key)
            copied += 1
    return copied


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[6, 8, 10, 12])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument(
        "--schemes", nargs="+", default=list(SCHEMES), choices=(*SCHEMES, *RANK_SCHEMES, *VARIANTS)
    )
    parser.add_argument("--threshold", type=float, default=1e-3, help="MSE / mean(Q*^2) counted as learnt")
    parser.add_argument("--check-every", type=int, default=10)
    parser.add_argument("--max-updates", type=int, default=40_000)
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides")
    parser.add_argument(
        "--reuse",
        type=Path,
        nargs="+",
        default=[],
        help="results files whose matching runs are copied, not run",
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "cliffwalk_study" / "cliffwalk_study.json"
    )
    args = parser.parse_args()
    results = json.loads(args.out.read_text()) if args.out.exists() else {"runs": []}
    for source in args.reuse:
        copied = reuse(results, source, args.schemes, args.n, args.seeds)
        print(f"reused {copied} runs from {source}", flush=True)
    done = {(r["scheme"], r["n"], r["seed"]) for r in results["runs"]}
    results["environment"] = environment()
    results["command"] = " ".join(["python", *sys.argv])
    for n in args.n:
        for seed in args.seeds:
            for scheme in args.schemes:
                if (scheme, n, seed) in done:
                    continue
                run = one_run(scheme, n, seed, args)
                results["runs"].append(run)
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(results, indent=1))
                print(
                    f"n={n} seed={seed} {scheme}: {run['updates']} updates"
                    f"{' (censored)' if run['censored'] else ''}, {run['seconds']:.1f}s",
                    flush=True,
                )
    results["summary"] = summary(results["runs"])  # bootstraps: once, at the end
    args.out.write_text(json.dumps(results, indent=1))
    for n, row in results["summary"].items():
        cells = ", ".join(
            f"{s} {c['median_updates']:.0f}"
            for s, c in row.items()
            if isinstance(c, dict) and "median_updates" in c
        )
        print(
            f"n={n}: median updates {cells}"
            + (f"; {row['rank_verdict']}" if "rank_verdict" in row else "")
            + "".join(
                f"; {row[key]}"
                for key in ("exact_order_verdict", "laber_rank_verdict", "schaul_verdict")
                if key in row
            )
        )


if __name__ == "__main__":
    main()
