"""The Blind Cliffwalk study's summary (scripts/studies/cliffwalk_study.py) on hand-made runs: the rank
study's probabilities and verdict (docs/results.md section 9c), from the rule's definition."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parents[2] / "scripts" / "studies"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("cliffwalk_study", STUDIES / "cliffwalk_study.py")
    module = sys.modules["cliffwalk_study"] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _runs(updates: dict[str, list[int]]) -> list[dict]:
    return [
        {"scheme": scheme, "n": 6, "seed": seed, "updates": u, "censored": False}
        for scheme, counts in updates.items()
        for seed, u in enumerate(counts)
    ]


def test_rank_study_counts_fewer_updates_as_better_and_applies_the_rule(study):
    # impper_rank needs fewer updates than per_rank on every pair of seeds: P = 1 and its CI
    # [1, 1] (every resample of all-ones averages 1); the oracle ties per_rank on every pair:
    # P = 0.5 (a tie counts a half); per_rank needs more updates than uniform on every pair: P = 0.
    row = study.summary(
        _runs(
            {
                "uniform": [100] * 6,
                "per_rank": [400, 500, 600, 700, 800, 900],
                "impper_rank": [100, 200, 300, 350, 380, 390],
                "oracle_rank": [400, 500, 600, 700, 800, 900],
            }
        )
    )["6"]
    assert row["impper_rank"]["p_fewer_updates_than_per_rank"]["p"] == pytest.approx(1.0)
    assert row["impper_rank"]["p_fewer_updates_than_per_rank"]["ci"] == pytest.approx([1.0, 1.0])
    assert row["oracle_rank"]["p_fewer_updates_than_per_rank"]["p"] == pytest.approx(0.5)
    assert row["per_rank"]["p_fewer_updates_than_uniform"]["p"] == pytest.approx(0.0)
    assert row["rank_verdict"] == {
        "correction": "helps",
        "oracle": "does not beat per_rank: nothing was there to correct",
    }


def test_rank_verdict_needs_both_the_iqm_and_the_probability(study):
    def row(impper_iqm, impper_ci, oracle_ci):
        return {
            "per_rank": {"iqm_log2_updates": 10.0},
            "impper_rank": {
                "iqm_log2_updates": impper_iqm,
                "p_fewer_updates_than_per_rank": {"ci": impper_ci},
            },
            "oracle_rank": {"iqm_log2_updates": 9.0, "p_fewer_updates_than_per_rank": {"ci": oracle_ci}},
        }

    assert study.rank_verdict(row(9.0, [0.6, 0.9], [0.55, 0.9])) == {
        "correction": "helps",
        "oracle": "beats per_rank",
    }
    assert (
        study.rank_verdict(row(9.0, [0.5, 0.9], [0.5, 0.9]))["correction"] == "does not help"
    )  # 0.5 in the CI
    assert study.rank_verdict(row(11.0, [0.6, 0.9], [0.6, 0.9]))["correction"] == "does not help"  # IQM above
