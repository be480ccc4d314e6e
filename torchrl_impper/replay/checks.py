"""Argument checks the replay components share: each returns the value it accepts, or raises a
``ValueError`` that names the argument and repeats the value."""

from __future__ import annotations

from numbers import Real
from typing import Any


def check_positive_int(name: str, value: int) -> int:
    """``value`` as an ``int`` >= 1, else a ``ValueError`` naming it."""
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {name}={value!r}.")
    return int(value)


def check_fraction(name: str, value: float) -> float:
    """``value`` as a ``float`` in [0, 1), else a ``ValueError`` naming it."""
    if not 0.0 <= value < 1.0:  # also refuses NaN
        raise ValueError(f"{name} must be in [0, 1), got {name}={value}.")
    return float(value)


def check_sweep_fraction(value: float) -> float:
    """``value`` as a ``float`` in (0, 1], else a ``ValueError`` that repeats it."""
    if isinstance(value, bool) or not isinstance(value, Real) or not 0.0 < value <= 1.0:  # NaN too
        raise ValueError(
            f"sweep_fraction must be a number in (0, 1], got sweep_fraction={value!r}: 1 sweeps "
            "every item, 0.1 a tenth of each fragment."
        )
    return float(value)


def sampleable_size(storage: Any, sampler: str) -> int:
    """The number of items in a 1-D, non-empty ``storage``; else the error that says why
    ``sampler`` cannot draw from it."""
    if storage.ndim > 1:
        raise ValueError(
            f"{sampler} needs a 1-D storage, got ndim={storage.ndim}: call data.reshape(-1) before extend."
        )
    size = len(storage)
    if size == 0:
        raise RuntimeError("Cannot sample from an empty storage.")
    return size


def or_nan(value: float | None) -> float:
    """A diagnostic value, ``None`` (not computed) as NaN."""
    return float("nan") if value is None else float(value)
