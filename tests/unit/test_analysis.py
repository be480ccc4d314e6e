"""Curve summaries and the rliable-based aggregates, against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import trim_mean

from torchrl_impper.analysis.curves import first_reach, normalized_auc, value_at
from torchrl_impper.analysis.stats import iqm_curve, iqm_with_ci, probability_of_improvement

FRAMES = np.array([1000, 2000, 3000, 4000])
VALUES = np.array([10.0, 50.0, 30.0, 90.0])


def test_first_reach_is_the_first_logged_frame_at_or_above_the_threshold():
    assert first_reach(FRAMES, VALUES, 30.0) == 2000
    assert first_reach(FRAMES, VALUES, 90.0) == 4000
    assert first_reach(FRAMES, VALUES, 91.0) == math.inf


def test_value_at_takes_the_last_log_at_or_before_the_frame():
    assert value_at(FRAMES, VALUES, 2999) == 50.0
    assert value_at(FRAMES, VALUES, 3000) == 30.0
    assert math.isnan(value_at(FRAMES, VALUES, 999))


def test_normalized_auc_is_the_trapezoidal_mean():
    # trapezoids: (10+50)/2, (50+30)/2, (30+90)/2 over equal spans -> mean of 30, 40, 60
    assert normalized_auc(FRAMES, VALUES) == pytest.approx(130 / 3)
    assert normalized_auc(np.array([0, 10]), np.array([2.0, 4.0])) == pytest.approx(3.0)


def test_iqm_is_the_25_percent_trimmed_mean_and_its_interval_holds_it():
    rng = np.random.default_rng(0)
    scores = {"a": rng.normal(size=12), "b": rng.normal(3.0, 1.0, size=12)}
    out = iqm_with_ci(scores, reps=300)
    for key, x in scores.items():
        assert out[key]["iqm"] == pytest.approx(trim_mean(x, 0.25))
        low, high = out[key]["ci"]
        assert low <= out[key]["iqm"] <= high and out[key]["runs"] == 12
    assert out["a"]["ci"][1] < out["b"]["ci"][0]  # 3 standard deviations apart: disjoint intervals


def test_probability_of_improvement_counts_pairs_with_half_for_ties():
    x, y = np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0])
    # pairs x > y: (1,0) (2,0) (3,2) (3,0) = 4, tie (2,2) = 0.5 -> 4.5 / 6
    out = probability_of_improvement(x, y, reps=200)
    assert out["p"] == pytest.approx(4.5 / 6)
    assert 0.0 <= out["ci"][0] <= out["p"] <= out["ci"][1] <= 1.0


def test_iqm_curve_matches_pointwise_trimmed_means():
    values = np.arange(40, dtype=float).reshape(8, 5) ** 1.5
    center, band = iqm_curve(values, reps=200)
    np.testing.assert_allclose(center, trim_mean(values, 0.25, axis=0))
    assert band.shape == (2, 5) and np.all(band[0] <= center) and np.all(center <= band[1])


def test_intervals_are_reproducible_and_leave_the_global_generator_alone():
    scores = {"a": np.arange(10.0) ** 1.5, "b": np.arange(10.0)}
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    first = iqm_with_ci(scores, reps=200)
    assert np.array_equal(np.random.get_state()[1], before)  # the caller's draws are not consumed
    assert iqm_with_ci(scores, reps=200) == first
    assert iqm_with_ci(scores, reps=200, seed=1) != first
    x, y = np.arange(10.0), np.arange(10.0)[::-1] + 0.5
    assert probability_of_improvement(x, y, reps=200) == probability_of_improvement(x, y, reps=200)
    curve = np.arange(30.0).reshape(10, 3)
    assert np.array_equal(iqm_curve(curve, reps=200)[1], iqm_curve(curve, reps=200)[1])
