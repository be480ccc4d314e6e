"""The TD sum model of Imp-PER: predict the sum of fresh priorities from O(1) features.

Paper eq. 7 models the normaliser of the real distribution,
:math:`Z = \\sum_i (|\\tilde\\delta_i| + \\epsilon)^\\alpha`, linearly in the stored priority mass
:math:`x_1 = \\sum_i (|\\delta_i| + \\epsilon)^\\alpha` (the sum-tree root) and the timestamp sum
:math:`x_2 = \\sum_i \\tau_i`:

.. math::  Z \\approx W_1 x_1 + W_2 x_2 + W_3 .

Rows come from sweeps of the memory split into fragments (eq. 9). A fragment of :math:`n_f` items
has a fragment-sized intercept, so this module fits on **per-item means** and scales back by the
item count:

.. math::

    \\frac{Z_f}{n_f} = W_1 \\frac{x_{1,f}}{n_f} + W_2 \\frac{x_{2,f}}{n_f} + W_3
    \\quad\\Longrightarrow\\quad
    \\hat Z = W_1 x_1 + W_2 x_2 + W_3\\, n .

With equal fragments this is eq. 8's least squares; it predicts the whole memory (or a memory that
is still filling) from rows fitted on fragments, where using :math:`W_3` as is would be off by the
factor :math:`M`. The smoothing of eq. 10 lives in the sampler, which owns the running state.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class TDSumModel:
    """Least-squares model of the fresh-priority sum on (stored sum, timestamp sum, count).

    Args:
        max_rows: how many fragment rows to keep (the oldest are dropped first).

    Examples:
        >>> import numpy as np
        >>> model = TDSumModel(max_rows=64)
        >>> n = np.full(8, 100.0)
        >>> x1 = np.linspace(10, 80, 8); x2 = np.array([5e3, 1e3, 7e3, 2e3, 9e3, 3e3, 8e3, 4e3])
        >>> model.add_rows(x1, x2, 2.0 * x1 + 0.01 * x2 + 0.5 * n, n)
        >>> model.fit()
        True
        >>> round(model.predict(x1.sum(), x2.sum(), n.sum()), 6)  # the whole memory
        1510.0
    """

    COEFFICIENTS = 3  # W1, W2, W3: the fit needs this rank

    def __init__(self, max_rows: int) -> None:
        if int(max_rows) < 1:
            raise ValueError(f"max_rows must be >= 1, got max_rows={max_rows}.")
        self.max_rows = int(max_rows)
        self.rows = np.zeros((0, 4))  # columns: x1, x2, z, n
        self.coef: np.ndarray | None = None  # W1, W2, W3 (per item)
        self.rank = 0  # numerical rank of the last fit's scaled design (COEFFICIENTS: identifiable)

    def add_rows(self, x1: np.ndarray, x2: np.ndarray, z: np.ndarray, n: np.ndarray) -> None:
        new = np.stack([x1, x2, z, n], axis=1).astype(np.float64)
        new = new[new[:, 3] > 0]
        self.rows = np.concatenate([self.rows, new])[-self.max_rows :]

    def fit(self) -> bool:
        """Least squares on per-item means; returns whether the paper's model is identifiable and
        usable.

        Columns are scaled to unit norm before solving (timestamps are ~1e7 while mean
        priorities are ~1). The scaled design must have full numerical rank
        (``numpy.linalg.matrix_rank``, :attr:`rank`): at the first sweep every stored priority
        is still the insertion maximum, :math:`x_1/n` is the same in every row, and :math:`W_1`
        cannot be told from :math:`W_3`. ``lstsq``'s minimum-norm split of the two then moves the
        prediction with :math:`x_1` for no reason in the data, so such a fit is refused
        (``coef`` is ``None``) until a sweep brings rows with different :math:`x_1/n`.
        """
        self.coef, self.rank = None, 0
        if len(self.rows) == 0:
            return False
        n = self.rows[:, 3]
        design = np.stack([self.rows[:, 0] / n, self.rows[:, 1] / n, np.ones_like(n)], axis=1)
        target = self.rows[:, 2] / n
        scale = np.linalg.norm(design, axis=0)
        scale[scale == 0] = 1.0
        self.rank = int(np.linalg.matrix_rank(design / scale))
        if self.rank < self.COEFFICIENTS:
            return False
        solution, *_ = np.linalg.lstsq(design / scale, target, rcond=None)
        coef = solution / scale
        self.coef = coef if np.all(np.isfinite(coef)) else None
        return self.coef is not None

    def unusable(self) -> str | None:
        """Why :meth:`predict` gives no estimate from the last fit (``None``: it can): ``"model
        not fitted"`` (no rows yet), ``"rank-deficient fit"`` or ``"degenerate fit"`` (a
        non-finite solution; a non-positive prediction also reads as degenerate)."""
        if len(self.rows) == 0:
            return "model not fitted"
        if self.rank < self.COEFFICIENTS:
            return "rank-deficient fit"
        return None if self.coef is not None else "degenerate fit"

    def predict(self, x1: float, x2: float, n: float) -> float | None:
        """:math:`\\hat Z = W_1 x_1 + W_2 x_2 + W_3 n`, or ``None`` when unfitted or unusable."""
        if self.coef is None or n <= 0:
            return None
        z = float(self.coef[0] * x1 + self.coef[1] * x2 + self.coef[2] * n)
        return z if np.isfinite(z) and z > 0 else None

    def state_dict(self) -> dict[str, Any]:
        return {"max_rows": self.max_rows, "rows": self.rows.copy(), "coef": self.coef, "rank": self.rank}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores rows and coefficients; this model's ``max_rows`` stays as configured."""
        self.rows = np.asarray(state["rows"], dtype=np.float64).reshape(-1, 4)[-self.max_rows :]
        self.coef = None if state["coef"] is None else np.asarray(state["coef"], np.float64)
        self.rank = int(state.get("rank", 0 if self.coef is None else self.COEFFICIENTS))
