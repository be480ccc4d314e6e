"""Imp-PER's sampler: proportional PER plus what the loss needs to correct for stale priorities.

Sampling is TorchRL's proportional PER (inverse CDF on the sum-tree, the same random draws as
:class:`~torchrl.data.PrioritizedSampler` for the same generator): item ``j`` is drawn with the
stored probability

.. math::  p_j = \\frac{(|\\delta_j| + \\epsilon)^\\alpha}{x_1}, \\qquad
           x_1 = \\sum_i (|\\delta_i| + \\epsilon)^\\alpha \\ \\text{(the sum-tree root)} .

On top of it the sampler keeps per-slot timestamps (:class:`SlotTimestamps`) and the TD sum model
(:class:`TDSumModel`) with the exponential smoothing of paper eq. 10,

.. math::

    \\tilde Z \\leftarrow \\rho_1 \\tilde Z + (1 - \\rho_1) \\hat Z, \\qquad
    \\min_q \\leftarrow \\rho_2 \\min_q + (1 - \\rho_2) \\frac{\\widehat{\\min}_{td}}{\\tilde Z},

and writes into every sampled batch ``stored_probability`` (:math:`p_j` at draw time) and
``impper_state``, the constants of the draw the loss needs for
:math:`q_j = (|\\tilde\\delta_j| + \\epsilon)^\\alpha / \\tilde Z`, one row per item with the
columns of :data:`IMPPER_STATE_FIELDS` (:math:`\\tilde Z`, :math:`\\min_q`, :math:`\\alpha`,
:math:`\\epsilon`, :math:`\\beta`; one key rather than five keeps the buffer's per-key cost down).
TorchRL's ``priority_weight`` is not computed: the loss computes Imp-PER's weights with
:func:`torchrl_impper.impper_weights`, where the fresh TD error is known.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.data import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay.sum_model import TDSumModel
from torchrl_impper.replay.timestamps import SlotTimestamps

FEATURES = ("timestamp", "age")
STAMP_SOURCES = ("last_write", "insertion")
IMPPER_STATE_FIELDS = ("predicted_sum", "min_q", "alpha", "eps", "beta")


def impper_state(batch, key: str = "impper_state") -> dict[str, torch.Tensor]:
    """The columns of a batch's ``"impper_state"`` entry by name (:data:`IMPPER_STATE_FIELDS`).

    >>> import torch
    >>> from tensordict import TensorDict
    >>> row = torch.tensor([10.0, 0.01, 0.6, 1e-8, 0.4], dtype=torch.float64)
    >>> state = impper_state(TensorDict(impper_state=row.expand(3, 5), batch_size=[3]))
    >>> state["predicted_sum"].tolist(), state["beta"].tolist()
    ([10.0, 10.0, 10.0], [0.4, 0.4, 0.4])
    """
    return dict(zip(IMPPER_STATE_FIELDS, batch[key].unbind(-1), strict=True))


def _check_fraction(name: str, value: float) -> float:
    if not 0.0 <= value < 1.0:
        raise ValueError(f"{name} must be in [0, 1), got {name}={value}.")
    return float(value)


def _check_positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {name}={value!r}.")
    return int(value)


class ImpPERSampler(PrioritizedSampler):
    """Prioritized sampler with timestamps and a predicted sum of fresh priorities.

    Use it with :class:`~torchrl_impper.TimestampWriter` (the writer owns the clock) in a
    :class:`~torchrl.data.TensorDictReplayBuffer` with a 1-D storage, and wrap the loss in
    :class:`~torchrl_impper.ImpPERLoss`. Call :class:`~torchrl_impper.ImpPERSchedule` once per
    training step to refit and predict the sum.

    Args:
        max_capacity: memory size.
        alpha: priority exponent :math:`\\alpha \\ge 0`.
        beta: PER importance exponent :math:`\\beta \\in [0, 1]` (anneal it with TorchRL's
            :class:`~torchrl.data.replay_buffers.LinearScheduler` on ``"beta"``).
        eps: priority offset :math:`\\epsilon > 0`.

    Keyword Args:
        num_fragments: :math:`M`, rows per sweep (eq. 9). Default 16 (the paper gives none).
        rho_sum: :math:`\\rho_1` of eq. 10. Default 0.3 (paper).
        rho_min: :math:`\\rho_2` of eq. 10. Default 0.3 (paper).
        feature: ``"timestamp"`` (paper: :math:`x_2 = \\sum_i \\tau_i`) or ``"age"``
            (:math:`x_2 = \\sum_i (t - \\tau_i)`).
        stamp: which stamp :math:`\\tau_i` is: ``"last_write"`` (the step the stored priority
            was last written, the default) or ``"insertion"``.
        history: how many sweeps' rows the model keeps (``history * num_fragments`` rows).
        dtype, reduction, max_priority_within_buffer: as :class:`~torchrl.data.PrioritizedSampler`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_impper import ImpPERSampler, TimestampWriter
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), sampler=ImpPERSampler(100, alpha=0.6, beta=0.4),
        ...     writer=TimestampWriter(), batch_size=8)
        >>> _ = rb.extend(TensorDict(obs=torch.randn(50, 3), batch_size=[50]))
        >>> batch = rb.sample()
        >>> batch["stored_probability"].shape, round(float(batch["stored_probability"][0]), 6)
        (torch.Size([8]), 0.02)
    """

    _IMPPER_SCHEMA_VERSION = 1

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        *,
        num_fragments: int = 16,
        rho_sum: float = 0.3,
        rho_min: float = 0.3,
        feature: str = "timestamp",
        stamp: str = "last_write",
        history: int = 4,
        dtype: torch.dtype = torch.float,
        reduction: str = "max",
        max_priority_within_buffer: bool = False,
    ) -> None:
        max_capacity = _check_positive_int("max_capacity", max_capacity)
        if not (alpha >= 0 and np.isfinite(alpha)):
            raise ValueError(f"alpha must be a finite number >= 0, got alpha={alpha}.")
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got beta={beta}.")
        if not (eps > 0 and np.isfinite(eps)):
            raise ValueError(f"eps must be a finite number > 0, got eps={eps}.")
        if feature not in FEATURES:
            raise ValueError(f"feature must be one of {FEATURES}, got feature={feature!r}.")
        if stamp not in STAMP_SOURCES:
            raise ValueError(f"stamp must be one of {STAMP_SOURCES}, got stamp={stamp!r}.")
        self.num_fragments = _check_positive_int("num_fragments", num_fragments)
        self.rho_sum = _check_fraction("rho_sum", rho_sum)
        self.rho_min = _check_fraction("rho_min", rho_min)
        self.feature = feature
        self.stamp = stamp
        self.history = _check_positive_int("history", history)
        self._timestamps = SlotTimestamps(max_capacity)
        self._insertion_recorded = False  # set by record_insertion, consumed by mark_update
        self._last_draw: torch.Tensor | None = None  # the index of the latest sample()
        super().__init__(
            max_capacity,
            alpha,
            beta,
            eps,
            dtype=dtype,
            reduction=reduction,
            max_priority_within_buffer=max_priority_within_buffer,
        )
        self._reset_model()

    # ----------------------------------------------------------------------------- state
    def _reset_model(self) -> None:
        self._model = TDSumModel(max_rows=self.history * self.num_fragments)
        self._predicted_sum: float | None = None  # smoothed Z~ (eq. 10)
        self._min_q: float | None = None  # smoothed min_q (eq. 10)
        self._sum_ratio = 1.0  # Z / x1 at the last sweep: the fallback when the model fails
        self._min_ratio = 1.0  # min fresh / min stored at the last sweep (maps the min-tree)
        self.fallback: str | None = "no sweep yet"
        self._publish()

    def _empty(self) -> None:
        super()._empty()
        self._timestamps.reset()
        self._last_draw = None
        self._reset_model()

    def _publish(self) -> None:
        """Builds the ``impper_state`` row copied (as an expanded view) into every sampled batch.

        A new tensor each time, never in-place: batches already handed out keep their values.
        """
        values = (self._predicted_sum, self._min_q, self._alpha, self._eps, self._beta)
        self._state = None if None in values else torch.tensor(values, dtype=torch.float64)

    @property
    def beta(self) -> float:
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        value = float(value)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got beta={value}.")
        self._beta = value
        self._publish()

    @property
    def alpha(self) -> float:
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        """Re-transforms the trees (as TorchRL does) and restarts the sum model.

        Fitted rows live in the old exponent's units, so they are dropped; the next sweep refits.
        """
        PrioritizedSampler.alpha.fset(self, value)
        self._reset_model()

    @property
    def eps(self) -> float:
        """:math:`\\epsilon`, the priority offset."""
        return self._eps

    @property
    def timestamps(self) -> SlotTimestamps:
        """The per-slot stamps and their running sums (read-only use)."""
        return self._timestamps

    @property
    def clock(self) -> int:
        """The frame clock as of the latest write (received from :class:`TimestampWriter`)."""
        return self._timestamps.clock

    @property
    def model_coefficients(self) -> np.ndarray | None:
        """:math:`(W_1, W_2, W_3)` of the sum model (per-item intercept), ``None`` if unfitted."""
        return self._model.coef

    @property
    def stored_sum(self) -> float:
        """:math:`x_1`, the sum-tree root (O(1))."""
        return float(self._sum_tree.query(0, self._max_capacity))

    @property
    def stored_min(self) -> float:
        """The smallest stored tree value :math:`\\min_i (|\\delta_i| + \\epsilon)^\\alpha`."""
        return float(self._min_tree.query(0, self._max_capacity))

    def stored_priorities(self) -> np.ndarray:
        """The stored tree values :math:`(|\\delta_i| + \\epsilon)^\\alpha` of slots ``0..size-1``
        (float64; they sum to :attr:`stored_sum`)."""
        return np.asarray(self._sum_tree[np.arange(self._timestamps.size)], dtype=np.float64)

    def feature_sum(self) -> float:
        """:math:`x_2`: the timestamp sum, or the age sum :math:`t\\,n - \\sum_i \\tau_i`."""
        ts = self._timestamps
        total = ts.stamp_sum(self.stamp)
        return float(total if self.feature == "timestamp" else ts.clock * ts.size - total)

    def _slot_features(self) -> np.ndarray:
        stamps = self._timestamps.stamps(self.stamp).astype(np.float64)
        return stamps if self.feature == "timestamp" else self._timestamps.clock - stamps

    # ----------------------------------------------------------------------------- writes
    def record_insertion(self, index: int | torch.Tensor, stamps: np.ndarray) -> None:
        """Called by :class:`TimestampWriter` with the slots it wrote and their stamps."""
        index = np.asarray(torch.as_tensor(index).reshape(-1).cpu())
        if index.size != stamps.size:
            raise ValueError(
                f"record_insertion got {index.size} indices and {stamps.size} stamps; "
                "the storage must be 1-D (call data.reshape(-1) before extend)."
            )
        self._timestamps.insert(index, stamps)
        self._insertion_recorded = True

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        """New items get the running max priority (PER's rule) and keep their insertion stamp."""
        if not self._insertion_recorded:
            raise RuntimeError(
                "ImpPERSampler received a write without timestamps: build the buffer with "
                "writer=torchrl_impper.TimestampWriter(), which owns the clock."
            )
        self._insertion_recorded = False
        slots = np.asarray(torch.as_tensor(index).reshape(-1))
        priority = torch.as_tensor(self.default_priority)
        self._write_priorities(slots, priority, float(priority))

    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Writes raw priorities ``|d|`` and stamps the written slots with the current clock.

        Refuses bad input without changing anything. The index of this sampler's latest draw
        (the batch's ``"index"``) skips the range check: it is in range by construction.
        """
        index, priority = torch.as_tensor(index), torch.as_tensor(priority).detach().cpu()
        if index is not self._last_draw:
            index = index.cpu()
            self._check_index(index)
        highest = self._check_priority(priority, index.numel())
        slots = index.reshape(-1).numpy()
        self._write_priorities(slots, priority, highest)
        self._timestamps.touch(slots)

    def _write_priorities(self, slots: np.ndarray, priority: torch.Tensor, highest: float) -> None:
        """``tree[slot] = (p + eps) ** alpha`` and the running max of the raw ``p`` (TorchRL's
        transform and rule, written with NumPy indices, which the trees take ~10x faster)."""
        if self._max_priority_within_buffer:  # TorchRL's own bookkeeping of a max that can leave
            PrioritizedSampler.update_priority(self, torch.from_numpy(slots), priority.to(self.dtype))
            return
        values = torch.pow(priority.reshape(-1) + self._eps, self._alpha).to(self.dtype).numpy()
        if values.size != slots.size:
            values = np.full(slots.size, values[0], dtype=values.dtype)
        self._sum_tree[slots] = values
        self._min_tree[slots] = values
        current = self._max_priority[0]
        if current is None or highest > current:
            slot = slots[int(np.argmax(values))]
            self._max_priority = (torch.tensor(highest, dtype=self.dtype), torch.tensor(int(slot)))

    def _check_index(self, index: torch.Tensor) -> None:
        if index.is_floating_point() or index.is_complex() or index.ndim > 1:
            raise ValueError(
                f"index must be a 0-d or 1-d integer tensor, got dtype={index.dtype} "
                f"shape={tuple(index.shape)}; ImpPERSampler needs a 1-D storage."
            )
        size = self._timestamps.size
        if index.numel() == 0:
            return
        low, high = (int(v) for v in torch.aminmax(index))
        if low < 0 or high >= size:
            bad = index[(index < 0) | (index >= size)].reshape(-1)[0]
            raise ValueError(
                f"index {int(bad)} is out of range: the memory holds {size} items (valid indices "
                "0..size-1); use the 'index' entry of a sampled batch."
            )

    @staticmethod
    def _check_priority(priority: torch.Tensor, count: int) -> float:
        """Refuses a wrong count, NaN, inf or negative values; returns the largest priority."""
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

    # ----------------------------------------------------------------------------- sampling
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        """Draws ``batch_size`` slots with probability :math:`p_j` (inverse CDF on the sum-tree)."""
        if storage.ndim > 1:
            raise ValueError(
                f"ImpPERSampler needs a 1-D storage, got ndim={storage.ndim}: call "
                "data.reshape(-1) before extend."
            )
        size = len(storage)
        if size == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        if self._state is None:
            self.predict()
        tree = self._sum_tree
        x1 = tree.query(0, size)
        if x1 <= 0:
            raise RuntimeError(f"the stored priorities sum to {x1}: nothing can be drawn")
        if self._rng is None:  # the same draws as TorchRL's PrioritizedSampler
            mass = np.random.uniform(0.0, x1, size=batch_size)
        else:
            mass = torch.rand(batch_size, generator=self._rng) * x1
        index = np.minimum(np.asarray(tree.scan_lower_bound(mass)), size - 1)
        stored = tree[index]
        while not stored.all():  # round-off landed on an empty slot: step left, as TorchRL does
            index = np.where(stored == 0, index - 1, index)
            if index.min() < 0:
                raise RuntimeError("no written slot left of a draw: the sum-tree is inconsistent")
            stored = tree[index]
        info = {
            "stored_probability": torch.from_numpy(stored / x1),
            "impper_state": self._state.expand(batch_size, len(IMPPER_STATE_FIELDS)),
        }
        self._last_draw = torch.from_numpy(index)
        return self._last_draw, info

    # ----------------------------------------------------------------------------- sum model
    def predict(self) -> None:
        """Predicts :math:`\\hat Z` from the O(1) features and smooths it (eq. 7, 10).

        Falls back to :math:`x_1 \\cdot Z/x_1|_{\\text{last sweep}}` (the stored sum before any
        sweep) when the model is unfitted or predicts a non-positive or non-finite sum; the reason
        is kept in :attr:`fallback`.
        """
        ts = self._timestamps
        x1 = self.stored_sum
        z_hat = self._model.predict(x1, self.feature_sum(), ts.size)
        if z_hat is None:
            self.fallback = "model not fitted" if not self._model.fitted else "degenerate fit"
            z_hat = x1 * self._sum_ratio
        else:
            self.fallback = None
        if not (np.isfinite(z_hat) and z_hat > 0):  # empty memory
            return
        self._predicted_sum = _smooth(self._predicted_sum, z_hat, self.rho_sum)
        min_q_hat = self.stored_min * self._min_ratio / self._predicted_sum
        self._min_q = _smooth(self._min_q, min_q_hat, self.rho_min)
        self._publish()

    def refit(self, td_error: torch.Tensor) -> dict[str, float]:
        """Refits the sum model from a sweep's fresh ``|td_error|`` of slots ``0..size-1``.

        The memory is split into ``num_fragments`` contiguous fragments, each one row
        ``(x1_f, x2_f, Z_f, n_f)`` (eq. 9). The sweep measures :math:`Z` and the minimum fresh
        priority exactly, so the smoothed state restarts from them. Returns diagnostics: the
        exact values, the smoothed values the weights used until now, and their errors.
        """
        n = self._timestamps.size
        fresh = torch.as_tensor(td_error).detach().reshape(-1).cpu().double().numpy()
        if fresh.size != n or n == 0:
            raise ValueError(f"refit needs one |td_error| per stored item: got {fresh.size} for {n} items.")
        if not (fresh.min() >= 0 and fresh.max() < np.inf):
            raise ValueError("refit got a NaN, inf or negative |td_error|; nothing was changed.")
        fresh = (fresh + self._eps) ** self._alpha
        stored = self.stored_priorities()
        features = self._slot_features()
        x1, x2 = stored.sum(), features.sum()
        model_before = self._model.predict(x1, x2, n)
        starts = np.unique(np.linspace(0, n, min(self.num_fragments, n) + 1).astype(np.int64)[:-1])
        counts = np.diff(np.append(starts, n)).astype(np.float64)
        self._model.add_rows(
            np.add.reduceat(stored, starts),
            np.add.reduceat(features, starts),
            np.add.reduceat(fresh, starts),
            counts,
        )
        fitted = self._model.fit()
        exact_sum, exact_min_q = float(fresh.sum()), float(fresh.min() / fresh.sum())
        diagnostics = {
            "exact_sum": exact_sum,
            "stored_sum": float(x1),
            "model_sum": float("nan") if model_before is None else model_before,
            "predicted_sum": _or_nan(self._predicted_sum),
            "sum_ape": _ape(self._predicted_sum, exact_sum),
            "exact_min_q": exact_min_q,
            "predicted_min_q": _or_nan(self._min_q),
            "min_q_ape": _ape(self._min_q, exact_min_q),
            "model_fitted": float(fitted),
            "model_rows": float(len(self._model.rows)),
        }
        self._sum_ratio = exact_sum / x1
        self._min_ratio = float(fresh.min() / stored.min())
        self._predicted_sum, self._min_q = exact_sum, exact_min_q
        self.fallback = None if fitted else "degenerate fit"
        self._publish()
        return diagnostics

    def diagnostics(self) -> dict[str, Any]:
        """The current smoothed state, the features and the fallback reason (``None`` if none)."""
        return {
            "predicted_sum": _or_nan(self._predicted_sum),
            "min_q": _or_nan(self._min_q),
            "stored_sum": self.stored_sum,
            "feature_sum": self.feature_sum(),
            "clock": self.clock,
            "size": self._timestamps.size,
            "fallback": self.fallback,
        }

    # ----------------------------------------------------------------------------- persistence
    def _settings(self) -> dict[str, Any]:
        """The options a saved sum model was fitted under; a checkpoint must match them."""
        return {
            "feature": self.feature,
            "stamp": self.stamp,
            "num_fragments": self.num_fragments,
            "history": self.history,
        }

    def _impper_state(self) -> dict[str, Any]:
        return {
            "_schema_version": self._IMPPER_SCHEMA_VERSION,
            "settings": self._settings(),
            "timestamps": self._timestamps.state_dict(),
            "model": self._model.state_dict(),
            "predicted_sum": self._predicted_sum,
            "min_q": self._min_q,
            "sum_ratio": self._sum_ratio,
            "min_ratio": self._min_ratio,
            "fallback": self.fallback,
            "rng": None if self._rng is None else self._rng.get_state(),
        }

    def _check_loadable(self, state: dict[str, Any]) -> None:
        """Refuses a state of another schema, capacity or sum-model setting before anything loads."""
        version = state.get("_schema_version")
        if version != self._IMPPER_SCHEMA_VERSION:
            raise ValueError(
                f"ImpPERSampler state has schema version {version}, this code reads "
                f"{self._IMPPER_SCHEMA_VERSION}: load it with the torchrl-impper that wrote it."
            )
        if state["settings"] != self._settings():
            raise ValueError(
                f"the checkpoint's sum model was fitted with {state['settings']}, this sampler has "
                f"{self._settings()}: build the sampler with the checkpoint's options."
            )
        saved_capacity = len(state["timestamps"]["inserted"])
        if saved_capacity != self._max_capacity:
            raise ValueError(
                f"the checkpoint holds {saved_capacity} slots, this sampler {self._max_capacity}: "
                "build the sampler with the checkpoint's capacity."
            )

    def _load_impper_state(self, state: dict[str, Any]) -> None:
        self._timestamps.load_state_dict(state["timestamps"])
        self._model.load_state_dict(state["model"])
        self._predicted_sum, self._min_q = state["predicted_sum"], state["min_q"]
        self._sum_ratio, self._min_ratio = state["sum_ratio"], state["min_ratio"]
        self.fallback = state["fallback"]
        if state["rng"] is not None and self._rng is not None:
            self._rng.set_state(state["rng"])
        self._publish()

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "impper": self._impper_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._check_loadable(state_dict["impper"])
        super().load_state_dict(state_dict)
        self._load_impper_state(state_dict["impper"])

    def dumps(self, path: str | Path) -> None:
        super().dumps(path)
        torch.save(self._impper_state(), Path(path).absolute() / "impper_sampler.pt")

    def loads(self, path: str | Path) -> None:
        state = torch.load(Path(path).absolute() / "impper_sampler.pt", weights_only=False)
        self._check_loadable(state)
        super().loads(path)
        self._load_impper_state(state)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, eps={self._eps}, "
            f"num_fragments={self.num_fragments}, rho_sum={self.rho_sum}, "
            f"rho_min={self.rho_min}, feature={self.feature!r}, stamp={self.stamp!r})"
        )


def _smooth(state: float | None, value: float, rho: float) -> float:
    """Exponential smoothing of eq. 10, started at the first value."""
    return value if state is None else rho * state + (1 - rho) * value


def _or_nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _ape(estimate: float | None, exact: float) -> float:
    """Absolute percentage error, in percent (eq. 13 for one point)."""
    return float("nan") if estimate is None else 100.0 * abs(estimate - exact) / abs(exact)
