"""The estimate of the fresh-priority sum :math:`\\tilde Z` and of :math:`\\min_q` (eq. 7-10).

:class:`FreshSumEstimator` takes numbers, never the sampler: the O(1) features of the memory
(:math:`x_1`, :math:`x_2`, :math:`n`, the stored minimum) to predict, and a sweep's per-slot
arrays to refit. The sampler owns one and publishes its state into every batch.

**Refit** (every K steps). The swept memory is split into ``num_fragments`` contiguous fragments,
each one row :math:`(x_{1,f}, x_{2,f}, Z_f, n_f)` of :class:`TDSumModel` (eq. 9). The sweep
measures :math:`Z` and the smallest fresh priority exactly, so the smoothed state restarts from
them; the per-item mean :math:`Z / n` and the ratio :math:`\\min_i q_i / \\min_i p_i` are kept
for the fallback below and for :math:`\\min_q`.

**Sub-sampled refit** (``sweep_fraction`` :math:`f < 1`). A sweep may measure only a uniform
random subset of each fragment, :math:`m_f \\approx f\\, n_f` of its :math:`n_f` items
(the schedule draws it). The fragment's fresh sum is then estimated as
:math:`\\hat Z_f = \\frac{n_f}{m_f} \\sum_{i \\in S_f} q_i`, unbiased under simple random
sampling without replacement; the stored sums :math:`x_{1,f}`, :math:`x_{2,f}` stay exact
(they are read from the trees and stamps, not from the network). The state restarts from the
estimate :math:`\\hat Z = \\sum_f \\hat Z_f` and from the subset's smallest fresh priority,
and the diagnostics say ``estimated_*`` instead of ``exact_*``. :class:`Sweep` carries what a
sweep measured, whole (:func:`full_sweep`) or sub-sampled (:func:`subsampled_sweep`).

**Predict** (every D steps). With the model's :math:`\\hat Z` and the smoothing of eq. 10:

.. math::

    \\tilde Z \\leftarrow \\rho_1 \\tilde Z + (1 - \\rho_1) \\hat Z, \\qquad
    \\min_q \\leftarrow \\rho_2 \\min_q + (1 - \\rho_2)
        \\frac{\\min_i p_i \\cdot r_{\\min}}{\\tilde Z},

where :math:`\\min_i p_i` is the min-tree root and :math:`r_{\\min}` the ratio of the last sweep.
When the model cannot be used (no rows yet; a rank-deficient design, which the first sweep
always gives, since every stored priority is still the insertion maximum; a non-positive or
non-finite prediction), :math:`\\hat Z` is the sum of each item's latest measured fresh priority:
its value at the last sweep, at its latest replay, or the swept per-item mean for an item
inserted since (before any sweep: its stored priority, so :math:`\\hat Z = x_1`); the sampler
keeps that sum. :attr:`FreshSumEstimator.fallback` says which case holds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from torchrl_impper.replay.checks import check_fraction, check_positive_int, or_nan
from torchrl_impper.replay.sum_model import TDSumModel


@dataclass(frozen=True)
class Sweep:
    """What one sweep measured: one row per fragment (eq. 9) and the memory's totals.

    Attributes:
        stored, features: per-fragment :math:`x_{1,f}` and :math:`x_{2,f}` (always exact).
        fresh: per-fragment :math:`Z_f`: exact, or :math:`\\frac{n_f}{m_f}` times the swept
            subset's sum.
        counts: :math:`n_f`, the items of each fragment (float64, as the model's rows).
        size: :math:`n`, the items in the memory.
        stored_sum, feature_sum: :math:`x_1`, :math:`x_2` of the whole memory.
        fresh_sum: :math:`Z` (exact), or the sum of the fragment estimates.
        fresh_min, stored_min: the smallest fresh and stored priority among the swept items.
        swept: how many items the network evaluated (``size`` when exact).
    """

    stored: np.ndarray
    features: np.ndarray
    fresh: np.ndarray
    counts: np.ndarray
    size: int
    stored_sum: float
    feature_sum: float
    fresh_sum: float
    fresh_min: float
    stored_min: float
    swept: int

    @property
    def exact(self) -> bool:
        """Whether every item was swept (the sums and minima are then exact)."""
        return self.swept == self.size


def fragment_starts(size: int, num_fragments: int) -> np.ndarray:
    """First slot of each of the (at most) ``num_fragments`` contiguous fragments of ``size`` slots."""
    return np.unique(np.linspace(0, size, min(num_fragments, size) + 1).astype(np.int64)[:-1])


def full_sweep(stored: np.ndarray, features: np.ndarray, fresh: np.ndarray, starts: np.ndarray) -> Sweep:
    """The exact :class:`Sweep` from per-slot arrays of the whole memory (slot order).

    Args:
        stored: per-slot stored priorities :math:`(|\\delta_i| + \\epsilon)^\\alpha`.
        features: per-slot :math:`x_2` terms (timestamps or ages).
        fresh: per-slot fresh priorities :math:`(|\\tilde\\delta_i| + \\epsilon)^\\alpha`.
        starts: the fragments' first slots (:func:`fragment_starts`).
    """
    n = fresh.size
    return Sweep(
        stored=np.add.reduceat(stored, starts),
        features=np.add.reduceat(features, starts),
        fresh=np.add.reduceat(fresh, starts),
        counts=np.diff(np.append(starts, n)).astype(np.float64),
        size=n,
        stored_sum=float(stored.sum()),
        feature_sum=float(features.sum()),
        fresh_sum=float(fresh.sum()),
        fresh_min=float(fresh.min()),
        stored_min=float(stored.min()),
        swept=n,
    )


def subsampled_sweep(
    stored: np.ndarray, features: np.ndarray, fresh: np.ndarray, index: np.ndarray, starts: np.ndarray
) -> Sweep:
    """A :class:`Sweep` whose fresh sums are estimated from the swept subset ``index``.

    Args:
        stored, features: per-slot arrays of the whole memory, as in :func:`full_sweep` (read
            from the trees and stamps: no network pass).
        fresh: the fresh priorities of the slots ``index`` only (same order).
        index: the swept slots, a uniform random subset of each fragment without repeats; every
            fragment needs at least one.
        starts: the fragments' first slots (:func:`fragment_starts`).

    Each fragment's sum is :math:`\\hat Z_f = \\frac{n_f}{m_f} \\sum_{i \\in S_f} q_i`, so
    :math:`E[\\hat Z_f] = Z_f`; with every slot swept it equals :func:`full_sweep`'s up to
    round-off.

    Examples:
        >>> import numpy as np
        >>> fresh = np.arange(1.0, 9.0)  # two fragments of four: sums 10 and 26
        >>> sweep = subsampled_sweep(np.ones(8), np.zeros(8), fresh[[0, 1, 6]], np.array([0, 1, 6]),
        ...                          np.array([0, 4]))
        >>> sweep.fresh.tolist(), sweep.fresh_sum, sweep.swept, sweep.exact
        ([6.0, 28.0], 34.0, 3, False)
    """
    n = stored.size
    counts = np.diff(np.append(starts, n)).astype(np.float64)
    fragment = np.searchsorted(starts, index, side="right") - 1
    swept = np.bincount(fragment, minlength=starts.size)
    if np.any(swept == 0):
        raise ValueError(
            f"a sub-sampled sweep needs at least one item of every fragment; fragments "
            f"{np.flatnonzero(swept == 0).tolist()} got none."
        )
    estimate = counts / swept * np.bincount(fragment, weights=fresh, minlength=starts.size)
    return Sweep(
        stored=np.add.reduceat(stored, starts),
        features=np.add.reduceat(features, starts),
        fresh=estimate,
        counts=counts,
        size=n,
        stored_sum=float(stored.sum()),
        feature_sum=float(features.sum()),
        fresh_sum=float(estimate.sum()),
        fresh_min=float(fresh.min()),
        stored_min=float(stored[index].min()),
        swept=int(index.size),
    )


class FreshSumEstimator:
    """Predicted :math:`\\tilde Z` and :math:`\\min_q`, smoothed (eq. 10), refitted from sweeps.

    Keyword Args:
        num_fragments: :math:`M`, rows per sweep (eq. 9). The paper gives none.
        history: how many sweeps' rows the model keeps (``history * num_fragments`` rows).
        rho_sum: :math:`\\rho_1` of eq. 10 (paper: 0.3).
        rho_min: :math:`\\rho_2` of eq. 10 (paper: 0.3).

    Examples:
        >>> import numpy as np
        >>> est = FreshSumEstimator(num_fragments=4, history=2, rho_sum=0.3, rho_min=0.3)
        >>> stored = np.ones(8); stamps = np.arange(1.0, 9.0); fresh = np.full(8, 0.5)
        >>> est.refit(stored, stamps, fresh)["exact_sum"]
        4.0
        >>> est.predicted_sum, est.min_q, est.fallback  # every stored p is 1: x1 says nothing yet
        (4.0, 0.125, 'rank-deficient fit')
        >>> est.predict(x1=6.0, x2=stamps.sum() + 10, n=8, stored_min=0.5, measured_sum=4.0)
        >>> round(est.predicted_sum, 6)  # the measured sum, not a minimum-norm extrapolation in x1
        4.0
    """

    def __init__(self, *, num_fragments: int, history: int, rho_sum: float, rho_min: float) -> None:
        self.num_fragments = check_positive_int("num_fragments", num_fragments)
        self.history = check_positive_int("history", history)
        self.rho_sum = check_fraction("rho_sum", rho_sum)
        self.rho_min = check_fraction("rho_min", rho_min)
        self.reset()

    def reset(self) -> None:
        """Forgets every row and the smoothed state (an emptied memory, a new ``alpha``)."""
        self.model = TDSumModel(max_rows=self.history * self.num_fragments)
        self.predicted_sum: float | None = None  # smoothed Z~ (eq. 10)
        self.min_q: float | None = None  # smoothed min_q (eq. 10)
        self.item_mean: float | None = None  # Z / n at the last sweep
        self.min_ratio = 1.0  # min fresh / min stored at the last sweep (maps the min-tree)
        self.fallback: str | None = "no sweep yet"

    def settings(self) -> dict[str, int]:
        """The options rows were fitted under; a saved state must match them."""
        return {"num_fragments": self.num_fragments, "history": self.history}

    def predict(
        self, *, x1: float, x2: float, n: int, stored_min: float, measured_sum: float | Callable[[], float]
    ) -> None:
        """Predicts :math:`\\hat Z` from the O(1) features and smooths it into the state.

        ``measured_sum`` is the sum of each item's latest measured fresh priority (its value at
        the last sweep, at its latest replay, or the swept per-item mean for an item inserted
        since; before any sweep, its stored priority), or a function computing it: it is read
        only when needed, so a prediction from a fitted model stays O(1). It is :math:`\\hat Z`
        when the model cannot be used: no rows yet, a rank-deficient design (the first sweep),
        or a non-positive or non-finite prediction; :attr:`fallback` names which. An empty memory (no positive
        estimate) leaves the state as it was.
        """
        z_hat = self.model.predict(x1, x2, n)
        if z_hat is None:
            self.fallback = self.model.unusable() or "degenerate fit"  # fitted, Z^ <= 0 or not finite
            z_hat = measured_sum() if callable(measured_sum) else measured_sum
        else:
            self.fallback = None
        if not (np.isfinite(z_hat) and z_hat > 0):
            return
        self.predicted_sum = _smooth(self.predicted_sum, z_hat, self.rho_sum)
        self.min_q = _smooth(self.min_q, stored_min * self.min_ratio / self.predicted_sum, self.rho_min)

    def fragment_starts(self, size: int) -> np.ndarray:
        """First slot of each fragment of a memory of ``size`` items (contiguous, near-equal)."""
        return fragment_starts(size, self.num_fragments)

    def refit(self, stored: np.ndarray, features: np.ndarray, fresh: np.ndarray) -> dict[str, float]:
        """Refits from a sweep of the whole memory: :meth:`refit_sweep` of :func:`full_sweep`.

        Args:
            stored: per-slot stored priorities :math:`(|\\delta_i| + \\epsilon)^\\alpha`.
            features: per-slot :math:`x_2` terms (timestamps or ages).
            fresh: per-slot fresh priorities :math:`(|\\tilde\\delta_i| + \\epsilon)^\\alpha`.
        """
        return self.refit_sweep(full_sweep(stored, features, fresh, self.fragment_starts(fresh.size)))

    def refit_sweep(self, sweep: Sweep) -> dict[str, float]:
        """Adds a sweep's rows, refits, and restarts the state from what the sweep measured.

        Returns what the sweep measured, what the state and the model said before it, and
        their absolute percentage errors. For an exact sweep the keys are ``exact_sum``,
        ``exact_min_q``, ``sum_ape``, ``min_q_ape``; for a sub-sampled one they are
        ``estimated_sum``, ``estimated_min_q``, ``sum_ape_vs_estimate``,
        ``min_q_ape_vs_estimate`` (errors against an estimate, not the truth), plus
        ``sweep_fraction`` and ``swept_items``.
        """
        x1, x2 = sweep.stored_sum, sweep.feature_sum
        model_before = self.model.predict(x1, x2, sweep.size)
        self.model.add_rows(sweep.stored, sweep.features, sweep.fresh, sweep.counts)
        fitted = self.model.fit()
        fresh_sum, fresh_min = sweep.fresh_sum, sweep.fresh_min
        min_q = fresh_min / fresh_sum
        measured, error = ("exact", "") if sweep.exact else ("estimated", "_vs_estimate")
        diagnostics = {
            f"{measured}_sum": fresh_sum,
            "stored_sum": x1,
            "model_sum": or_nan(model_before),
            "predicted_sum": or_nan(self.predicted_sum),
            f"sum_ape{error}": _ape(self.predicted_sum, fresh_sum),
            f"{measured}_min_q": min_q,
            "predicted_min_q": or_nan(self.min_q),
            f"min_q_ape{error}": _ape(self.min_q, min_q),
            "model_fitted": float(fitted),
            "model_rows": float(len(self.model.rows)),
            "model_rank": float(self.model.rank),
        }
        if not sweep.exact:
            diagnostics.update(sweep_fraction=sweep.swept / sweep.size, swept_items=float(sweep.swept))
        self.item_mean = fresh_sum / sweep.size
        self.min_ratio = fresh_min / sweep.stored_min
        self.predicted_sum, self.min_q = fresh_sum, min_q
        self.fallback = self.model.unusable()
        return diagnostics

    _STATE_KEYS = ("predicted_sum", "min_q", "item_mean", "min_ratio", "fallback")

    def state_dict(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), **{key: getattr(self, key) for key in self._STATE_KEYS}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        for key in self._STATE_KEYS:
            setattr(self, key, state[key])


def _smooth(state: float | None, value: float, rho: float) -> float:
    """Exponential smoothing of eq. 10, started at the first value."""
    return value if state is None else rho * state + (1 - rho) * value


def _ape(estimate: float | None, exact: float) -> float:
    """Absolute percentage error, in percent (eq. 13 for one point)."""
    return float("nan") if estimate is None else 100.0 * abs(estimate - exact) / abs(exact)
