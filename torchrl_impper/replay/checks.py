"""Argument checks the replay components share: each returns the value it accepts, or raises an
:class:`OptionError` (a ``ValueError``) that names the argument and repeats the value."""

from __future__ import annotations

import inspect
from numbers import Real
from typing import Any, cast

import numpy as np
import torch


class OptionError(ValueError):
    """A refused argument; :attr:`option` is its name, so that a caller that took the value from a
    config field names that field (``trainers/config.py``) without reading the message."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # pickled whole (a Ray actor's error)
        return type(self), (self.option, str(self))


def bind_options(target: type, options: dict[str, Any]) -> dict[str, Any]:
    """``options`` as ``target``'s constructor binds its keyword-only parameters, with the
    defaults filled in, for a check before the constructor's positional arguments (a buffer, a
    loss) exist; a ``TypeError`` names a missing or unknown option."""
    signature = inspect.signature(cast(Any, target).__init__)  # TorchRL's define __new__(*args, **kwargs)
    parameters = signature.parameters.values()
    positional = [None] * sum(p.kind is p.POSITIONAL_OR_KEYWORD for p in parameters)  # self too
    try:
        bound = signature.bind(*positional, **options)
    except TypeError as err:
        raise TypeError(f"{target.__name__}: {err}") from None
    bound.apply_defaults()
    return {p.name: bound.arguments[p.name] for p in parameters if p.kind is p.KEYWORD_ONLY}


def check_positive_int(name: str, value: int) -> int:
    """``value`` as an ``int`` >= 1, else an :class:`OptionError` naming it."""
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise OptionError(name, f"{name} must be an integer >= 1, got {name}={value!r}.")
    return int(value)


def check_alpha(alpha: float) -> float:
    """A priority (or rank) exponent: finite and >= 0, else an :class:`OptionError` that repeats it."""
    if not (alpha >= 0 and np.isfinite(alpha)):  # also False for NaN
        raise OptionError("alpha", f"alpha must be a finite number >= 0, got alpha={alpha}.")
    return float(alpha)


def check_beta(beta: float) -> float:
    """An importance exponent in [0, 1], else an :class:`OptionError` that repeats it."""
    if not 0.0 <= beta <= 1.0:  # also False for NaN
        raise OptionError("beta", f"beta must be in [0, 1], got beta={beta}.")
    return float(beta)


def check_eps(eps: float) -> float:
    """A priority offset: finite and > 0, else an :class:`OptionError` that repeats it."""
    if not (eps > 0 and np.isfinite(eps)):
        raise OptionError("eps", f"eps must be a finite number > 0, got eps={eps}.")
    return float(eps)


def check_fraction(name: str, value: float) -> float:
    """``value`` as a ``float`` in [0, 1), else an :class:`OptionError` naming it."""
    if not 0.0 <= value < 1.0:  # also refuses NaN
        raise OptionError(name, f"{name} must be in [0, 1), got {name}={value}.")
    return float(value)


def check_sweep_fraction(value: float) -> float:
    """``value`` as a ``float`` in (0, 1], else an :class:`OptionError` that repeats it."""
    if isinstance(value, bool) or not isinstance(value, Real) or not 0.0 < value <= 1.0:  # NaN too
        raise OptionError(
            "sweep_fraction",
            f"sweep_fraction must be a number in (0, 1], got sweep_fraction={value!r}: 1 sweeps "
            "every item, 0.1 a tenth of each fragment.",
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


def check_priority(priority: torch.Tensor, count: int) -> float:
    """Refuses a priority update whose ``priority`` has neither 1 nor ``count`` elements, or holds a
    NaN, an inf or a negative value; returns the largest priority."""
    if priority.numel() not in (1, count):
        raise ValueError(
            f"priority has {priority.numel()} elements for {count} indices: pass one "
            "priority per index (or a single number)."
        )
    low, high = (float(v) for v in torch.aminmax(priority))
    if not (low >= 0 and high < float("inf")):  # also False for NaN
        flat = priority.reshape(-1)
        bad = flat[~(torch.isfinite(flat) & (flat >= 0))][0]
        raise ValueError(
            f"priority must be finite and >= 0, got {float(bad)}: pass |td_error| (check the "
            "loss for NaN/inf before updating priorities)."
        )
    return float(high)


def check_slots(index: torch.Tensor, size: int, sampler: str, *, skip: int | None = None) -> None:
    """Refuses a float, complex or N-d ``index``, or one outside ``0..size-1`` (entries equal to
    ``skip`` pass: TorchRL's ``MaxValueWriter`` marks slots it did not write with -1)."""
    if index.is_floating_point() or index.is_complex() or index.ndim > 1:
        raise ValueError(
            f"index must be a 0-d or 1-d integer tensor, got dtype={index.dtype} "
            f"shape={tuple(index.shape)}; {sampler} needs a 1-D storage."
        )
    if index.numel() == 0:
        return
    low, high = (int(v) for v in torch.aminmax(index))
    if low >= 0 and high < size:  # the every-step case: no mask built
        return
    outside = (index < 0) | (index >= size)
    if skip is not None:
        outside &= index != skip
    if outside.any():
        bad = index[outside].reshape(-1)[0]
        raise ValueError(
            f"index {int(bad)} is out of range: the memory holds {size} items (valid indices "
            "0..size-1); use the 'index' entry of a sampled batch."
        )


def check_sweep_index(index: np.ndarray, count: int, size: int) -> None:
    """Refuses the slots of a sub-sampled sweep unless they are ``count`` distinct integers in
    ``0..size-1`` (one per fresh ``|td_error|``)."""
    if index.size != count or count == 0:
        raise ValueError(f"refit got {count} |td_error| for {index.size} swept slots: pass one per index.")
    if not np.issubdtype(index.dtype, np.integer):
        raise ValueError(f"the swept index must hold integers, got dtype={index.dtype}.")
    if index.min() < 0 or index.max() >= size:
        raise ValueError(
            f"the swept index must lie in 0..{size - 1} (the stored items), got {index.min()}..{index.max()}."
        )
    if np.unique(index).size != index.size:
        raise ValueError("the swept index repeats slots: draw each fragment's subset without replacement.")


def or_nan(value: float | None) -> float:
    """A diagnostic value, ``None`` (not computed) as NaN."""
    return float("nan") if value is None else float(value)
