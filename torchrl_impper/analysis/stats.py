"""Aggregate statistics over seeds, following Agarwal et al. (2021) through ``rliable``.

* Interquartile mean (IQM): the mean of the middle 50% of runs (``rliable.metrics.aggregate_iqm``,
  i.e. ``scipy.stats.trim_mean(x, 0.25)`` over runs).
* 95% confidence intervals: percentile intervals of the stratified bootstrap over runs
  (``rliable.library.get_interval_estimates``; with one task the strata are the one task).
* Probability of improvement :math:`P(X > Y) = \\frac{1}{mn}\\sum_{i,j} [S(x_i, y_j)]`, with
  :math:`S = 1` if :math:`x_i > y_j`, :math:`1/2` on ties (the Mann-Whitney U statistic divided by
  :math:`mn`), with its own bootstrap interval.

Scores are ``(runs, tasks)`` arrays; curves are ``(runs, points)`` for one task.
Install with ``pip install -e .[studies]``.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as err:  # optional: only the studies and plots need it
        raise ImportError("aggregating results needs rliable: pip install -e .[studies]") from err
    return library, metrics


@contextmanager
def _seeded(seed: int):
    """rliable's stratified bootstraps draw from NumPy's global generator (its ``random_state``
    argument reaches arch but not the draws), so the draws are seeded here and the caller's global
    state is restored afterwards: the same scores give the same intervals in every run."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def iqm_with_ci(scores: dict[str, np.ndarray], *, reps: int = 2000, seed: int = 0) -> dict[str, dict]:
    """IQM and its 95% stratified-bootstrap CI for each entry of ``scores`` (``(runs, tasks)``)."""
    library, metrics = _rliable()
    scores = {k: np.asarray(v, dtype=np.float64).reshape(len(v), -1) for k, v in scores.items()}
    with _seeded(seed):
        points, intervals = library.get_interval_estimates(
            scores,
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
        )
    return {
        k: {"iqm": float(points[k][0]), "ci": [float(c) for c in intervals[k][:, 0]], "runs": len(scores[k])}
        for k in scores
    }


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, *, reps: int = 2000, seed: int = 0
) -> dict[str, object]:
    """:math:`P(X > Y)` between two methods' ``(runs, tasks)`` scores, with a 95% bootstrap CI."""
    library, metrics = _rliable()
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    with _seeded(seed):
        points, intervals = library.get_interval_estimates(
            {"pair": [x, y]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps,
        )
    return {"p": float(points["pair"][0]), "ci": [float(c) for c in intervals["pair"][:, 0]]}


def iqm_curve(values: np.ndarray, *, reps: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """IQM over runs at each point of ``values[run, point]`` and its ``(2, points)`` 95% CI."""
    library, metrics = _rliable()
    values = np.asarray(values, dtype=np.float64)
    with _seeded(seed):
        points, intervals = library.get_interval_estimates(
            {"curve": values[:, None, :]},
            lambda x: np.array([metrics.aggregate_iqm(x[..., i]) for i in range(x.shape[-1])]),
            reps=reps,
        )
    return points["curve"], intervals["curve"]
