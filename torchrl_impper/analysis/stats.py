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


def _iqm(logs: np.ndarray) -> np.ndarray:
    """The IQM over runs (axis -1), as rliable's ``aggregate_iqm``: the 25%-trimmed mean."""
    from scipy.stats import trim_mean  # rliable's own dependency (the studies extra)

    return trim_mean(logs, 0.25, axis=-1)


def gap_split(lazy, exact, oracle, *, reps: int = 2000, seed: int = 0) -> dict:
    """docs/results.md section 9f's quantities from three schemes' scores where lower is better
    (log2(updates); pass a score where higher is better negated, as IQM(-x) = -IQM(x)), I the
    IQM: the gap ``G = I(lazy) - I(oracle)``, what a scheme closes ``E = I(lazy) - I(exact)``,
    ``f = E / G`` and ``D = E - G / 2`` (> 0 when f > 1/2 and G > 0). 95% percentile CIs from
    ``reps`` bootstrap resamples, each scheme's runs resampled independently; ``f``'s interval is
    over the resamples with G > 0, and ``resamples_gap_not_positive`` counts the others."""
    rng = np.random.default_rng(seed)
    logs = [np.asarray(x, dtype=float).reshape(-1) for x in (lazy, exact, oracle)]

    def quantities(i_lazy, i_exact, i_oracle):
        gap, closed = i_lazy - i_oracle, i_lazy - i_exact
        with np.errstate(divide="ignore", invalid="ignore"):
            fraction = np.where(gap > 0, closed / gap, np.nan)
        return {"gap": gap, "closed": closed, "fraction": fraction, "d": closed - gap / 2}

    point = quantities(*(_iqm(x) for x in logs))
    boot = quantities(*(_iqm(x[rng.integers(0, len(x), size=(reps, len(x)))]) for x in logs))
    out: dict[str, object] = {}
    for name, value in point.items():
        draws = boot[name][np.isfinite(boot[name])]
        ci = [float(c) for c in np.percentile(draws, [2.5, 97.5])] if draws.size else [np.nan, np.nan]
        out[name] = {"value": float(value), "ci": ci}
    out["resamples_gap_not_positive"] = int(np.sum(~(boot["gap"] > 0)))
    out["reps"] = reps
    return out


def half_the_gap(split: dict) -> str:
    """Section 9f's rule 1 on a :func:`gap_split`: by the CI of ``D``."""
    low, high = split["d"]["ci"]
    return (
        "closes at least half" if low > 0 else "closes less than half" if high < 0 else "half: not detected"
    )
