"""Scalar summaries of one learning curve ``(frames, values)`` (frames increasing)."""

from __future__ import annotations

import numpy as np


def first_reach(frames: np.ndarray, values: np.ndarray, threshold: float) -> float:
    """The first logged frame whose value is ``>= threshold``; ``inf`` if none is."""
    hit = np.flatnonzero(np.asarray(values) >= threshold)
    return float(frames[hit[0]]) if hit.size else float("inf")


def value_at(frames: np.ndarray, values: np.ndarray, frame: float) -> float:
    """The last value logged at or before ``frame`` (``nan`` before the first log)."""
    i = np.searchsorted(frames, frame, side="right") - 1
    return float(values[i]) if i >= 0 else float("nan")


def normalized_auc(frames: np.ndarray, values: np.ndarray) -> float:
    """Area under the curve divided by its frame span: the curve's trapezoidal mean value,
    :math:`\\frac{1}{f_n - f_0}\\int_{f_0}^{f_n} v(f)\\,df`."""
    frames = np.asarray(frames, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if frames.size < 2:
        return float(values[0])
    return float(np.sum((values[1:] + values[:-1]) * np.diff(frames)) / (2 * (frames[-1] - frames[0])))
