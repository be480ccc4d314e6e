"""``impper-report`` and the data-utilization summary on a user's own (tiny) Hydra sweep."""

from __future__ import annotations

import itertools
import json
import math
import shutil
import subprocess
import sys
from collections import Counter
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from tests.integration.helpers import cli, load_script
from torchrl_impper.analysis.runs import find_runs, group_runs

STUDIES = Path(__file__).resolve().parents[2] / "scripts" / "studies"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sweep")
    proc = cli("-m", "debug=smoke", "replay=per,impper", "seed=0,1", f"hydra.sweep.dir={folder}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return folder


def report(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``impper-report`` as a user runs it (the installed command)."""
    command = shutil.which("impper-report")
    assert command, "impper-report is not installed: pip install -e .[dev]"
    return subprocess.run([command, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_report_prints_one_row_per_scheme_with_the_iqm_of_the_runs(sweep):
    proc = report(str(sweep), "--reps", "50")
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0].startswith("| task | scheme | runs | last frame | final eval/return")
    rows = {line.split(" | ")[1]: line for line in lines[2:]}
    assert sorted(rows) == ["impper", "per"]
    for scheme, members in group_runs(find_runs(sweep), "replay.name").items():
        finals = sorted(run.curve("eval/return")[1][-1] for run in members)  # two runs: IQM = mean
        cells = rows[scheme[0]].strip("| ").split(" | ")
        assert cells[2:4] == ["2", "400"]
        assert float(cells[4].split(" [")[0]) == pytest.approx(sum(finals) / 2, rel=1e-3)
        low, high = map(float, cells[4].split(" [")[1].rstrip("]").split(", "))
        assert finals[0] - 1e-9 <= low <= high <= finals[1] + 1e-9


@pytest.mark.slow
def test_report_draws_one_band_per_group_from_a_sweep_folder(sweep, tmp_path):
    out = tmp_path / "figures" / "curves.png"
    proc = report(str(sweep), "--plot", str(out), "--reps", "50")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.stat().st_size > 10_000  # a real PNG with drawn content
    panels = json.loads(out.with_suffix(".json").read_text())["panels"]
    assert list(panels) == ["CartPole-v1"]
    groups = panels["CartPole-v1"]
    assert sorted(groups) == ["impper", "per"]
    for curve in groups.values():
        assert curve["runs"] == 2 and curve["frames"] == [200, 400]
        bands = zip(curve["ci_low"], curve["iqm"], curve["ci_high"], strict=True)
        assert all(lo <= mid <= hi for lo, mid, hi in bands)


def test_a_curve_of_one_point_is_drawn_as_a_marker():
    """A short budget logs one evaluation: a line of one point is invisible (issue #46)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_impper.analysis.plotting import plot_iqm_curves

    fig, ax = plt.subplots()
    plot_iqm_curves(ax, {"per": (np.array([400]), np.array([[10.0], [12.0], [14.0]]))}, reps=20)
    markers = [line for line in ax.get_lines() if line.get_marker() == "o"]
    assert len(markers) == 1 and list(markers[0].get_xdata()) == [400]
    plt.close(fig)


@pytest.mark.slow
def test_report_marks_reference_values_and_names_a_bad_one(sweep, tmp_path):
    out = tmp_path / "curves.png"
    args = (str(sweep), "--plot", str(out), "--reps", "20")
    proc = report(*args, "--reference", "CartPole-v1:per=475")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(out.with_suffix(".json").read_text())["references"] == [["CartPole-v1", "per", 475.0]]
    proc = report(*args, "--reference", "CartPole-v1:oracle=1")
    assert proc.returncode != 0 and "CartPole-v1:oracle" in proc.stderr


@pytest.mark.slow
def test_report_names_a_missing_metric(sweep):
    proc = report(str(sweep), "--metric", "eval/nope")
    assert proc.returncode != 0
    assert "eval/nope" in proc.stderr and "eval/return" in proc.stderr
    assert proc.stderr.count("\n") == 1  # one line


@pytest.fixture(scope="module")
def study():
    return load_script("studies/data_utilization.py")


RANK_RUNS = STUDIES.parents[1] / "results" / "rank_study" / "runs" / "rank_cartpole"  # issue #36's runs


def test_the_study_report_groups_every_scheme_of_a_cell(study):
    """The report's grouping keeps the rank schemes (it once kept only the proportional ones, and
    the rank cell's report showed uniform alone), and refuses a scheme it does not know instead
    of dropping its runs."""
    groups = study.by_scheme(study.finished_runs(RANK_RUNS))
    assert {scheme: len(runs) for scheme, runs in groups.items()} == dict.fromkeys(study.RANK_REPLAYS, 10)
    assert all(run.get("replay.name") == scheme for scheme, runs in groups.items() for run in runs)


def test_the_study_report_refuses_runs_of_an_unknown_scheme(study, monkeypatch):
    monkeypatch.setattr(study, "ALL_REPLAYS", ("uniform", "per_rank", "impper_rank"))
    with pytest.raises(SystemExit, match=r"runs of oracle_rank .*add the scheme to ALL_REPLAYS"):
        study.by_scheme(study.finished_runs(RANK_RUNS))


def test_a_variant_runs_as_its_replay_with_its_overrides_and_is_reported_by_its_folder(study, tmp_path):
    """Issue #49's cells run ``per_rank_exact`` (``per_rank`` re-sorted after every update): the
    run's command selects ``replay=per_rank`` with the override, and the report groups the run
    under the variant's name, which only its folder holds."""
    from torchrl_impper.analysis.variants import replay_overrides

    assert replay_overrides("per_rank_exact") == ["replay=per_rank", "+replay.sampler.resort_after=1e-09"]
    assert replay_overrides("laber_rank") == ["replay=laber_rank"]
    cell = tmp_path / "laber_cartpole"
    shutil.copytree(RANK_RUNS / "per_rank_s0", cell / "per_rank_exact_s0")
    shutil.copytree(RANK_RUNS / "per_rank_s1", cell / "per_rank_s1")
    groups = study.by_scheme(study.finished_runs(cell))
    assert {scheme: [r.get("seed") for r in runs] for scheme, runs in groups.items()} == {
        "per_rank": [1],
        "per_rank_exact": [0],
    }
    shutil.move(cell / "per_rank_s1", cell / "per_rank_s4")  # a folder whose seed is not the run's
    with pytest.raises(SystemExit, match=r"per_rank_s4: the folder's seed is not the run's seed=1"):
        study.by_scheme(study.finished_runs(cell))


def _laber_summary(study, aucs: dict[str, list[float]]) -> dict:
    """A cell summary's ``auc`` row and runs as summarize_cell makes them, from each scheme's AUCs."""
    scores = {scheme: np.array(x) for scheme, x in aucs.items()}
    row = {scheme: study.iqm_ci(x, 200) for scheme, x in scores.items()}
    for better, worse in study.PAIRS:
        if better in scores and worse in scores:
            row[f"p_{better}_better_than_{worse}"] = study.improvement_ci(scores[better], scores[worse], 200)
    return {"metrics": {"auc": row}, "runs": {s: [{"auc": v} for v in x] for s, x in aucs.items()}}


def test_laber_verdict_follows_section_9js_rule(study):
    """Every laber_rank run above every per_rank run, and below every oracle_rank run: P = 1 and 0
    exactly, so "beats per_rank" and "the oracle still beats laber_rank". The gap is
    I(oracle) - I(per_rank) = 0.8 and laber_rank closes 0.7 of it, more than half, in every
    resample (the groups do not overlap), so D = 0.7 - 0.4 = 0.3 with a CI above 0."""
    spread = [0.0, 0.01, 0.02, 0.03, 0.04]
    summary = _laber_summary(
        study,
        {
            "per_rank": [0.1 + d for d in spread],
            "laber_rank": [0.8 + d for d in spread],
            "oracle_rank": [0.9 + d for d in spread],
            "per_rank_exact": [0.8 + d for d in spread],  # the same as laber_rank: nothing detected
        },
    )
    verdict = study.laber_verdict(summary, "auc", 200)
    assert verdict["vs_per_rank"] == "beats per_rank"
    assert verdict["vs_exact_order"] == "not detected"
    assert verdict["oracle_vs_per_rank"] == "beats per_rank"
    assert verdict["oracle"] == "the oracle still beats laber_rank"
    split = verdict["gap_split"]
    assert split["gap"]["value"] == pytest.approx(0.8) and split["closed"]["value"] == pytest.approx(0.7)
    assert split["d"]["value"] == pytest.approx(0.3) and split["d"]["ci"][0] > 0
    assert verdict["half_the_gap"] == "closes at least half"
    line = study.laber_words(verdict)
    assert line.startswith("metric: auc; vs_per_rank: beats per_rank;")
    assert "half_the_gap: closes at least half" in line
    assert "G 0.8 [" in line and "D 0.3 [" in line


def test_laber_verdict_words_where_laber_rank_is_worse_and_no_oracle_ran(study):
    """laber_rank below per_rank in every pair: "worse than per_rank"; without oracle_rank runs
    there is no gap, and the verdict says nothing of it."""
    summary = _laber_summary(
        study, {"per_rank": [0.5, 0.51, 0.52, 0.53, 0.54], "laber_rank": [0.1, 0.11, 0.12, 0.13, 0.14]}
    )
    verdict = study.laber_verdict(summary, "auc", 200)
    assert verdict == {"metric": "auc", "vs_per_rank": "worse than per_rank"}


def test_issue_49s_cells_are_rank_cartpole_and_minatar_breakout_learners(study):
    cartpole, minatar = study.CELLS["laber_cartpole"], study.CELLS["laber_minatar"]
    assert cartpole.overrides == study.CELLS["rank_cartpole"].overrides
    assert minatar.overrides == study.CELLS["minatar_breakout"].overrides
    assert set(cartpole.replays) == {
        "per",
        "per_rank",
        "per_rank_exact",
        "impper_rank",
        "oracle_rank",
        "laber_rank",
    }
    assert cartpole.compared == minatar.compared == ("laber_rank", "per_rank", "oracle_rank")
    assert cartpole.verdict_metric == minatar.verdict_metric == "auc"


@pytest.mark.slow
def test_data_utilization_summary_on_the_sweep(sweep, study):
    groups = {scheme: runs for (scheme,), runs in group_runs(find_runs(sweep), "replay.name").items()}
    cell = study.Cell("smoke", (), ("per", "impper"), threshold=15.0)
    summary = study.summarize_cell(cell, groups, reps=50)
    assert summary["budget_frames"] == 400
    final = summary["metrics"]["final_return"]
    for scheme in ("per", "impper"):
        assert final[scheme]["runs"] == 2
        finals = [study.run_metrics(run, cell)["final_return"] for run in groups[scheme]]
        assert min(finals) <= final[scheme]["iqm"] <= max(finals)
    assert 0.0 <= final["p_impper_better_than_per"]["p"] <= 1.0
    for run in groups["per"]:  # issue #34's metric: the mean of the last five evaluations
        rows = (run.path / "logs/metrics/scalars/eval/return.csv").read_text().split()  # frame,value
        last = [float(row.split(",")[1]) for row in rows][-5:]
        assert study.run_metrics(run, cell)["last5_return"] == pytest.approx(sum(last) / len(last))
    assert list(summary["staleness"]) == ["impper"]  # PER never sweeps; Imp-PER logs at its sweeps
    assert 0.0 <= summary["staleness"]["impper"]["tv_distance"] <= 1.0
    table = study.markdown_tables({"cells": {"smoke": summary}})
    assert "| final_return |" in table and "P(impper > per)" in table and "Staleness (impper" in table
    assert "(paper:" not in table  # a cell without Table 8 values names none


@pytest.mark.slow
def test_data_utilization_table_puts_the_papers_score_beside_ours(sweep, study):
    groups = {scheme: runs for (scheme,), runs in group_runs(find_runs(sweep), "replay.name").items()}
    cell = study.Cell("smoke", (), ("per", "impper"), threshold=15.0, paper={"per": 800.0, "impper": 1360.0})
    table = study.markdown_tables({"cells": {"smoke": study.summarize_cell(cell, groups, reps=20)}})
    header = next(line for line in table.splitlines() if line.startswith("| metric |"))
    best = next(line for line in table.splitlines() if line.startswith("| best_return |"))
    columns = dict(zip(header.split(" | ")[1:], best.split(" | ")[1:], strict=True))
    assert columns["per"].endswith("(paper: 800)") and columns["impper"].endswith("(paper: 1360)")
    assert "(paper:" not in next(line for line in table.splitlines() if line.startswith("| final_return |"))


def test_data_utilization_runner_skips_a_run_another_runner_holds(study, tmp_path):
    run_dir = tmp_path / "cartpole" / "per_s0"
    run_dir.mkdir(parents=True)
    (run_dir / "partial.csv").write_text("in progress")
    with study.claimed(run_dir) as mine:
        assert mine
        message = study.run_one(study.CELLS["cartpole"], "per", 0, tmp_path)
        assert "another runner" in message
        assert (run_dir / "partial.csv").read_text() == "in progress"  # not cleared, not restarted
    with study.claimed(run_dir) as mine:
        assert mine  # released with its holder


def _best_scores(impper_iqm, impper_ci, oracle_ci):
    """A ``best_return`` row as ``summarize_cell`` writes it, with PER's IQM at 1000."""
    return {
        "best_return": {
            "per": {"iqm": 1000.0, "ci": [900.0, 1100.0], "runs": 5},
            "impper": {"iqm": impper_iqm, "ci": [impper_iqm - 100, impper_iqm + 100], "runs": 5},
            "oracle": {"iqm": 1000.0, "ci": [900.0, 1100.0], "runs": 2},
            "p_impper_better_than_per": {"p": sum(impper_ci) / 2, "ci": list(impper_ci)},
            "p_oracle_better_than_per": {"p": sum(oracle_ci) / 2, "ci": list(oracle_ci)},
        }
    }


@pytest.mark.parametrize(
    ("impper_iqm", "impper_ci", "oracle_ci", "claim", "oracle"),
    [
        # Issue #20's rule: reproduces iff IQM(impper) > IQM(per) and the CI of P(impper > per)
        # lies above 0.5; the oracle beats PER iff the CI of P(oracle > per) lies above 0.5.
        # Otherwise (issue #48) "not detected" where the CI contains 0.5, "refuted" where it lies
        # below 0.5 (the claim excluded).
        (1360.0, (0.6, 0.9), (0.55, 0.8), "reproduces", "beats PER"),
        (1360.0, (0.45, 0.9), (0.3, 0.7), "not detected", "does not beat PER"),
        (1360.0, (0.5, 0.9), (0.5, 0.9), "not detected", "does not beat PER"),  # 0.5 is in it
        (900.0, (0.6, 0.9), (0.1, 0.4), "not detected", "does not beat PER"),  # IQM below PER's
        (900.0, (0.1, 0.4), (0.1, 0.4), "refuted at this scale", "does not beat PER"),  # CI below 0.5
        (900.0, (0.1, 0.5), (0.1, 0.4), "not detected", "does not beat PER"),  # 0.5 is in it
    ],
)
def test_study_verdict_follows_the_rule_fixed_before_the_runs(
    study, impper_iqm, impper_ci, oracle_ci, claim, oracle
):
    verdict = study.verdict(_best_scores(impper_iqm, impper_ci, oracle_ci))
    assert verdict["metric"] == "best_return"
    assert verdict["claim"] == claim
    assert verdict["oracle"].startswith(oracle)
    assert verdict["seeds"] == "per 5, impper 5, oracle 2"


@pytest.mark.parametrize(
    ("correction_iqm", "correction_ci", "oracle_ci", "helps", "oracle"),
    [
        # Section 9c's rule on the rank schemes: helps iff IQM(impper_rank) > IQM(per_rank) and
        # the CI of P(impper_rank > per_rank) lies above 0.5; the same CI for oracle_rank.
        (1360.0, (0.6, 0.9), (0.55, 0.8), "helps", "beats per_rank"),
        (1360.0, (0.5, 0.9), (0.5, 0.9), "does not help", "does not beat per_rank"),
        (900.0, (0.6, 0.9), (0.6, 0.9), "does not help", "beats per_rank"),  # IQM below per_rank's
    ],
)
def test_study_verdict_on_the_rank_schemes(study, correction_iqm, correction_ci, oracle_ci, helps, oracle):
    scores = _best_scores(correction_iqm, correction_ci, oracle_ci)["best_return"]
    row = {f"{scheme}_rank": value for scheme, value in scores.items() if not scheme.startswith("p_")}
    row["p_impper_rank_better_than_per_rank"] = {"p": sum(correction_ci) / 2, "ci": list(correction_ci)}
    row["p_oracle_rank_better_than_per_rank"] = {"p": sum(oracle_ci) / 2, "ci": list(oracle_ci)}
    cell = study.CELLS["rank_cartpole"]
    verdict = study.verdict({"auc": row}, cell.verdict_metric, None, cell.compared)
    assert verdict["correction"] == helps and "claim" not in verdict
    assert verdict["oracle"].startswith(oracle)
    # the default scheme names find no proportional pair in a rank row
    assert study.verdict({"auc": row}, "auc") is None


def test_study_verdict_is_none_without_both_schemes(study):
    row = _best_scores(1360.0, (0.6, 0.9), (0.6, 0.9))["best_return"]
    del row["p_impper_better_than_per"]
    assert study.verdict({"best_return": row}) is None


@pytest.mark.parametrize(
    ("impper_ci", "claim"),
    [
        ((0.3, 0.7), "reproduces"),  # no difference detected, as Table 8's 0% says
        ((0.5, 0.9), "reproduces"),  # 0.5 is in the CI
        ((0.6, 0.9), "refuted at this scale"),  # Imp-PER better: not Table 8's 0%
        ((0.1, 0.4), "refuted at this scale"),  # Imp-PER worse
    ],
)
def test_study_verdict_where_the_paper_claims_no_gain(study, impper_ci, claim):
    """Section 8's Reacher: Table 8 gives Imp-PER and Org-PER -10 each, a gain of 0."""
    row = _best_scores(1000.0, impper_ci, (0.3, 0.7))["best_return"]
    verdict = study.verdict({"last5_return": row}, "last5_return", claimed_gain=0.0)
    assert (verdict["metric"], verdict["claim"]) == ("last5_return", claim)


def test_the_table8_cells_read_the_mean_of_the_last_five_evaluations(study):
    """Issue #34's cells: the verdict metric, the gains the paper claims, the settings the design
    fixes (20 episodes, oracle R = 10, 1e5 or 3e5 steps)."""
    cells = {name: cell for name, cell in study.CELLS.items() if name.startswith("table8_")}
    assert {cell.verdict_metric for cell in cells.values()} == {"last5_return"}
    gains = {name: study.claimed_gain(cell) for name, cell in cells.items()}
    assert gains["table8_reacher"] == 0.0
    assert gains["table8_inverted_pendulum"] == pytest.approx((275 - 105) / 105)  # +162%
    assert gains["table8_hopper"] == pytest.approx(950 / 800 - 1)  # +18.8%
    for cell in cells.values():
        assert {"eval.episodes=20", "replay.refresh_every=10", "experiment=paper_mujoco"} <= set(
            cell.overrides
        )
    assert "collector.total_frames=300000" in cells["table8_hopper"].overrides


def test_mean_gain_is_the_mean_of_the_tasks_relative_gains(study):
    """The paper's "+51%": the plain mean over tasks of (impper - per) / |per|. With constant
    scores per scheme the IQMs are those constants and every bootstrap resample gives the same."""

    def cell(per, impper):
        return {"runs": {"per": [{"m": v} for v in per], "impper": [{"m": v} for v in impper]}}

    cells = {"a": cell([1.0] * 4, [2.0] * 4), "b": cell([-10.0] * 5, [-5.0] * 5), "c": {"runs": {"per": []}}}
    gain = study.mean_gain(cells, "m", reps=50)
    assert gain["tasks"] == ["a", "b"]  # c lacks Imp-PER
    assert gain["mean_gain"] == pytest.approx((1.0 + 0.5) / 2)
    assert gain["ci"] == pytest.approx([0.75, 0.75])
    assert gain["per_iqm"] == pytest.approx({"a": 1.0, "b": -10.0})
    spread = study.mean_gain({"a": cell([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], [9.0] * 8)}, "m", reps=200)
    assert spread["mean_gain"] == pytest.approx(9.0 / 4.5 - 1)  # IQM of 1..8: the mean of 3..6
    assert spread["ci"][0] < spread["mean_gain"] < spread["ci"][1]


def test_weight_scale_check_reads_the_shift_against_the_wider_half_width(study):
    """Section 8's pre-registered check: a scheme moved if its IQM shifted between Adam eps 1e-4
    and 1e-8 by more than the half-width of its wider 95% CI; the scale matters "if PER's and
    Imp-PER's IQMs move" (the design's words): both, not either (issue #48)."""

    def cell(per, impper):  # (iqm, lo, hi) per scheme, seeds 0-4
        metrics = {s: {"iqm": v[0], "ci": [v[1], v[2]]} for s, v in (("per", per), ("impper", impper))}
        metrics["p_impper_better_than_per"] = {"p": 0.5, "ci": [0.2, 0.8]}
        runs = {s: [{"seed": k} for k in range(5)] for s in ("per", "impper")}
        return {"metrics": {"last5_return": metrics}, "runs": runs}

    base = cell(per=(100.0, 80.0, 120.0), impper=(200.0, 150.0, 250.0))  # half-widths 20, 50
    # per: +30 against max(20, 10) = 20 moved; impper: -40 against max(50, 5) = 50 within
    check = cell(per=(130.0, 120.0, 140.0), impper=(160.0, 155.0, 165.0))
    scale = study.weight_scale(base, check)
    assert scale["schemes"]["per"]["moved"] and scale["schemes"]["per"]["shift"] == pytest.approx(30.0)
    assert not scale["schemes"]["impper"]["moved"]
    assert scale["schemes"]["impper"]["half_width"] == pytest.approx(50.0)
    assert scale["schemes"]["per"]["seeds"] == [0, 1, 2, 3, 4]
    assert not scale["scale_matters"]  # PER moved and Imp-PER did not: not "PER's and Imp-PER's"
    both = study.weight_scale(base, cell(per=(130.0, 120.0, 140.0), impper=(260.0, 255.0, 265.0)))
    assert both["scale_matters"]  # per +30 against 20, impper +60 against 50: both moved
    only_impper = study.weight_scale(base, cell(per=(110.0, 95.0, 125.0), impper=(260.0, 255.0, 265.0)))
    assert only_impper["schemes"]["impper"]["moved"] and not only_impper["scale_matters"]
    calm = study.weight_scale(base, cell(per=(110.0, 95.0, 125.0), impper=(160.0, 155.0, 165.0)))
    assert not calm["scale_matters"]  # per +10 within 20, impper -40 within 50
    assert study.weight_scale(base, {"metrics": {}, "runs": {}}) is None


@pytest.mark.slow
def test_report_names_a_gain_folder_that_is_not_a_cell(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(STUDIES / "data_utilization.py"),
            "report",
            "--gain-also",
            str(tmp_path / "nope"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "--gain-also" in proc.stderr and "nope" in proc.stderr and "paper_walker2d" in proc.stderr


def test_weight_scale_check_refuses_unpaired_seeds(study):
    def cell(seeds):
        metrics = {"per": {"iqm": 1.0, "ci": [0.0, 2.0]}}
        return {"metrics": {"last5_return": metrics}, "runs": {"per": [{"seed": k} for k in seeds]}}

    with pytest.raises(ValueError, match=r"per's seeds differ, \[0, 1\] against \[0, 2\]"):
        study.weight_scale(cell([0, 1]), cell([0, 2]))


# Issue #48: the exact bootstrap, checked against every resample enumerated by its definition


def _quantiles_by_definition(values: list[float]) -> list[float]:
    """The 2.5% and 97.5% quantiles of equally likely ``values``: at level q, the smallest v with
    at least a fraction q of the values at or below it."""
    ordered = sorted(values)
    return [ordered[math.ceil(q * len(ordered)) - 1] for q in (Fraction(1, 40), Fraction(39, 40))]


def _iqm_by_definition(sample: list[float]) -> float:
    """The interquartile mean: the mean of the sorted sample without its lowest and highest
    floor(n / 4) values."""
    ordered, cut = sorted(sample), len(sample) // 4
    return sum(ordered[cut : len(ordered) - cut]) / (len(ordered) - 2 * cut)


def _every_resample(x: list[float]) -> list[list[float]]:
    """All n^n ordered resamples of ``x`` with replacement, each as likely as the others."""
    return [[x[i] for i in draw] for draw in itertools.product(range(len(x)), repeat=len(x))]


def _improvement_by_definition(x: list[float], y: list[float]) -> float:
    """P(X > Y): the fraction of pairs (x_i, y_j) with x_i > y_j, a tie counting one half."""
    return sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y) / (len(x) * len(y))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_resamples_are_every_multiset_with_its_number_of_ordered_draws(study, n):
    draws, counts, ways = study.resamples(n)
    seen = Counter(tuple(sorted(draw)) for draw in itertools.product(range(n), repeat=n))
    assert {tuple(row): int(w) for row, w in zip(draws.tolist(), ways, strict=True)} == dict(seen)
    assert (counts.sum(axis=1) == n).all() and study.distinct_resamples(n) == len(seen)


@pytest.mark.parametrize("x", [[3.0, 1.0], [2.0, 7.0, 7.0], [5.0, 1.0, 4.0, 9.0], [9.0, 2.0, 6.0, 6.0, 1.0]])
def test_exact_iqm_ci_is_the_quantiles_over_every_resample(study, x):
    exact = study.iqm_ci(np.array(x), reps=10)
    assert exact["bootstrap"] == "exact" and exact["runs"] == len(x)
    assert exact["iqm"] == pytest.approx(_iqm_by_definition(x))
    reference = _quantiles_by_definition([_iqm_by_definition(r) for r in _every_resample(x)])
    assert exact["ci"] == pytest.approx(reference)


@pytest.mark.parametrize(
    ("x", "y"),
    [
        ([1.0, 3.0], [2.0, 0.0]),
        ([1.0, 2.0, 2.0], [2.0, 0.0, 3.0]),  # ties count one half
        ([4.0, 1.0, 2.0], [2.0, 0.0, 3.0, 1.0]),  # groups of different sizes
        ([5.0, 5.0, 5.0], [5.0, 5.0]),  # every pair a tie
    ],
)
def test_exact_improvement_ci_is_the_quantiles_over_every_pair_of_resamples(study, x, y):
    exact = study.improvement_ci(np.array(x), np.array(y), reps=10)
    assert exact["bootstrap"] == "exact"
    assert exact["p"] == pytest.approx(_improvement_by_definition(x, y))
    values = [_improvement_by_definition(a, b) for a in _every_resample(x) for b in _every_resample(y)]
    assert exact["ci"] == pytest.approx(_quantiles_by_definition(values))


def test_the_bootstrap_is_sampled_beyond_the_enumeration_limit(study, monkeypatch):
    """10 runs have 92,378 distinct resamples (enumerated for the IQM), a pair of them 92,378^2
    (sampled); below the limit nothing is enumerated."""
    x, y = np.arange(10.0), np.arange(10.0) + 0.5
    assert study.iqm_ci(x, reps=20)["bootstrap"] == "exact"
    sampled = study.improvement_ci(x, y, reps=20)
    assert sampled["bootstrap"] == "20 resamples"
    assert sampled["p"] == pytest.approx(_improvement_by_definition(list(x), list(y)))
    monkeypatch.setattr(study, "EXACT_LIMIT", 1)
    assert study.iqm_ci(np.array([1.0, 2.0]), reps=20)["bootstrap"] == "20 resamples"


def _row(iqms: dict[str, float], p_ci=(0.4, 0.6)) -> dict:
    """One metric's row with the given IQMs and the CI of P(impper > per) and P(oracle > per)."""
    row: dict = {scheme: {"iqm": iqm, "ci": [iqm, iqm], "runs": 5} for scheme, iqm in iqms.items()}
    for better in ("impper", "oracle"):
        row[f"p_{better}_better_than_per"] = {"p": 0.5, "ci": list(p_ci)}
    return row


@pytest.mark.parametrize(
    ("iqms", "ceiling", "claim"),
    [
        (
            {"uniform": 1000.0, "per": 1000.0, "impper": 1000.0, "oracle": 1000.0},
            1000.0,
            "not testable at the ceiling",
        ),
        # within 0.1% of the ceiling is at it (IDP's episodes that stay up score 9,359.1-9,359.9)
        ({"per": 9359.1, "impper": 9360.0, "oracle": 9351.0}, 9360.0, "not testable at the ceiling"),
        ({"per": 9350.0, "impper": 9360.0, "oracle": 9360.0}, 9360.0, "not detected"),  # 10 below: room
        ({"uniform": 276.0, "per": 1000.0, "impper": 1000.0, "oracle": 1000.0}, 1000.0, "not detected"),
    ],
)
def test_study_verdict_is_not_testable_where_every_scheme_is_at_the_ceiling(study, iqms, ceiling, claim):
    verdict = study.verdict({"best_return": _row(iqms)}, ceiling=ceiling)
    assert verdict["claim"] == claim
    assert (verdict["oracle"] == claim) == (claim == "not testable at the ceiling")
    assert study.verdict({"best_return": _row(iqms)})["claim"] == "not detected"  # no ceiling known


def test_the_table8_ceilings_are_the_tasks_highest_returns(study):
    """1,000 steps of InvertedPendulum's reward 1; of InvertedDoublePendulum's 10 - (y_tip - 2)^2
    (penalties >= 0 apart), with the tip at its highest, both poles upright."""
    gymnasium = pytest.importorskip("gymnasium")
    mujoco = pytest.importorskip("mujoco")
    env = gymnasium.make("InvertedDoublePendulum-v5").unwrapped
    env.data.qpos[:] = 0.0
    mujoco.mj_forward(env.model, env.data)
    tip = env.data.site_xpos[0][2]
    assert study.CELLS["table8_inverted_double_pendulum"].ceiling == pytest.approx(
        1000 * (10 - (tip - 2) ** 2)
    )
    assert (
        study.CELLS["table8_inverted_pendulum"].ceiling
        == study.CELLS["table8_inverted_pendulum_eps8"].ceiling
    )
    assert study.CELLS["table8_inverted_pendulum"].ceiling == 1000.0
    assert study.CELLS["table8_hopper"].ceiling is None


def test_reachers_ceiling_is_its_rewards_bound(study):
    """Reacher-v5's reward, -|fingertip - target| - 0.1 |a|^2, is at most 0 on every step (random
    actions, the largest the action space allows among them), so a return is at most 0."""
    gymnasium = pytest.importorskip("gymnasium")
    env = gymnasium.make("Reacher-v5")
    env.reset(seed=0)
    env.action_space.seed(0)
    rewards = [env.step(env.action_space.sample())[1] for _ in range(200)]
    rewards.append(env.step(env.action_space.high)[1])
    assert max(rewards) <= 0.0 and study.CELLS["table8_reacher"].ceiling == 0.0


def test_largest_mean_gain_is_imp_per_at_every_ceiling(study):
    per = {"a": 500.0, "b": 900.0}
    assert study.largest_mean_gain(per, {"a": 1000.0, "b": 1000.0}) == pytest.approx(
        (500 / 500 + 100 / 900) / 2
    )
    assert study.largest_mean_gain(per, {"a": 1000.0, "b": None}) == math.inf


@pytest.mark.parametrize(
    ("ci", "most", "word"),
    [
        ([-0.1, 0.3], 0.30, "not testable at the ceiling"),  # even at the ceilings below the paper's
        ([-0.1, 0.3], math.inf, "refuted"),  # the CI ends below the paper's 0.5
        ([0.1, 0.9], math.inf, "consistent"),
        ([-0.1, 0.9], math.inf, "not detected"),
    ],
)
def test_summary_verdict_sets_the_gain_against_the_papers_own(study, ci, most, word):
    assert study.summary_verdict(ci, paper=0.5, most=most) == word


def test_laber_verdict_leaves_the_gap_unmeasured_with_fewer_than_three_oracle_seeds(study):
    """Section 9j: with fewer than 3 oracle_rank seeds in a cell, rule 2 is reported as not
    measured (MinAtar's oracle runs only as the budget allows)."""
    spread = [0.0, 0.01, 0.02, 0.03, 0.04]
    aucs = {
        "per_rank": [0.1 + d for d in spread],
        "laber_rank": [0.8 + d for d in spread],
        "oracle_rank": [0.9, 0.91],
    }
    verdict = study.laber_verdict(_laber_summary(study, aucs), "auc", 200)
    assert verdict == {
        "metric": "auc",
        "vs_per_rank": "beats per_rank",
        "gap": "not measured: fewer than 3 oracle_rank seeds",
    }
