"""Imp-PER's sampler: proportional PER plus what the loss needs to correct for stale priorities.

Sampling is TorchRL's proportional PER (inverse CDF on the sum-tree, the same random draws as
:class:`~torchrl.data.PrioritizedSampler` for the same generator): item ``j`` is drawn with the
stored probability

.. math::  p_j = \\frac{(|\\delta_j| + \\epsilon)^\\alpha}{x_1}, \\qquad
           x_1 = \\sum_i (|\\delta_i| + \\epsilon)^\\alpha \\ \\text{(the sum-tree root)} .

On top of it the sampler keeps per-slot timestamps (:class:`SlotTimestamps`), owns a
:class:`~torchrl_impper.replay.estimator.FreshSumEstimator` (the sum model and the smoothing of
eq. 10, fed with the features the sampler reads: :math:`x_1`, :math:`x_2`, :math:`n`, the stored
minimum), and writes into every sampled batch ``stored_probability`` (:math:`p_j` at draw time) and
``impper_state``, the constants of the draw the loss needs for
:math:`q_j = (|\\tilde\\delta_j| + \\epsilon)^\\alpha / \\tilde Z`, one row per item with the
columns of :data:`IMPPER_STATE_FIELDS` (:math:`\\tilde Z`, :math:`\\min_q`, :math:`\\alpha`,
:math:`\\epsilon`, :math:`\\beta`; one key rather than five keeps the buffer's per-key cost down).
TorchRL's ``priority_weight`` is not computed: the loss computes Imp-PER's weights with
:func:`torchrl_impper.impper_weights`, where the fresh TD error is known.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torchrl.data import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay.checks import (
    check_alpha,
    check_beta,
    check_eps,
    check_positive_int,
    check_priority,
    check_slots,
    check_sweep_index,
    or_nan,
    sampleable_size,
)
from torchrl_impper.replay.estimator import FreshSumEstimator, full_sweep, subsampled_sweep
from torchrl_impper.replay.staleness import staleness
from torchrl_impper.replay.state_file import load_state
from torchrl_impper.replay.timestamps import SlotTimestamps


@dataclass(frozen=True)
class Feature:
    """One choice of the sum model's :math:`x_2`, read from the slots' timestamps :math:`\\tau_i`.

    Attributes:
        total: ``(timestamps, stamp_sum) -> x2`` of the whole memory, in O(1) from the running
            stamp sum.
        per_slot: ``(timestamps, stamps) ->`` the per-slot terms, which a sweep sums per fragment.
    """

    total: Callable[[SlotTimestamps, float], float]
    per_slot: Callable[[SlotTimestamps, np.ndarray], np.ndarray]


FEATURES = {  # the sampler's ``feature`` argument
    "timestamp": Feature(lambda ts, total: total, lambda ts, stamps: stamps),  # paper: sum of tau_i
    "age": Feature(lambda ts, total: ts.clock * ts.size - total, lambda ts, stamps: ts.clock - stamps),
}
STAMP_SOURCES = ("last_write", "insertion")
IMPPER_STATE_FIELDS = ("predicted_sum", "min_q", "alpha", "eps", "beta")
IMPPER_FILE = "impper_sampler.pt"  # dumps/loads: the Imp-PER state beside the trees' files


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

    _IMPPER_SCHEMA_VERSION = 2  # 2: each slot's latest measured fresh priority
    # PrioritizedSampler's property (untyped here): (raw max priority, its slot), None before a write
    _max_priority: tuple[Any, Any]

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
        max_capacity = check_positive_int("max_capacity", max_capacity)
        alpha, beta, eps = check_alpha(alpha), check_beta(beta), check_eps(eps)
        if feature not in FEATURES:
            raise ValueError(f"feature must be one of {tuple(FEATURES)}, got feature={feature!r}.")
        if stamp not in STAMP_SOURCES:
            raise ValueError(f"stamp must be one of {STAMP_SOURCES}, got stamp={stamp!r}.")
        self.estimator = FreshSumEstimator(
            num_fragments=num_fragments, history=history, rho_sum=rho_sum, rho_min=rho_min
        )
        self.feature = feature
        self.stamp = stamp
        self._timestamps = SlotTimestamps(max_capacity)
        # each slot's latest measured fresh priority (its sweep value, its latest replay, or the
        # swept per-item mean for an item inserted since): the estimate of Z the model falls back on
        self._measured = np.zeros(max_capacity)
        self._insertion_recorded = False  # set by record_insertion, consumed by mark_update
        self._forget_draw()
        super().__init__(
            max_capacity,
            alpha,
            beta,
            eps,
            dtype=dtype,
            reduction=reduction,
            max_priority_within_buffer=max_priority_within_buffer,
        )
        self._publish()

    # ----------------------------------------------------------------------------- state
    def _forget_draw(self) -> None:
        self._last_draw: torch.Tensor | None = None  # the index of the latest sample()
        self._last_draw_version = -1  # its in-place version counter when it was handed out

    def _empty(self) -> None:
        super()._empty()
        self._timestamps.reset()
        self._measured[:] = 0.0
        self._forget_draw()
        self.estimator.reset()
        self._publish()

    def _publish(self) -> None:
        """Builds the ``impper_state`` row copied (as an expanded view) into every sampled batch.

        A new tensor each time, never in-place: batches already handed out keep their values.
        """
        values = (self.estimator.predicted_sum, self.estimator.min_q, self._alpha, self._eps, self._beta)
        # NumPy builds the row in a third of torch.tensor's time; it runs on every beta step
        self._state = None if None in values else torch.from_numpy(np.array(values, dtype=np.float64))

    @property
    def beta(self) -> float:
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = check_beta(float(value))
        self._publish()

    @property
    def alpha(self) -> float:
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        """Re-transforms the trees (as TorchRL does) and restarts the estimator.

        Fitted rows live in the old exponent's units, so they are dropped; the next sweep refits.
        A NaN, infinite or negative value is refused before anything changes.
        """
        PrioritizedSampler.alpha.fset(self, check_alpha(value))
        self.estimator.reset()
        self._measured[: self._timestamps.size] = self.stored_priorities()  # the old units are gone
        self._publish()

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
        return self.estimator.model.coef

    @property
    def fallback(self) -> str | None:
        """Why the latest :math:`\\tilde Z` is not the model's prediction (``None``: it is)."""
        return self.estimator.fallback

    @property
    def max_priority(self) -> float | None:
        """The raw running maximum priority new items get (``None`` before any write)."""
        value = self._max_priority[0]
        return None if value is None else float(value)

    @property
    def stored_sum(self) -> float:
        """:math:`x_1`, the sum-tree root (O(1))."""
        return float(self._sum_tree.query(0, self._max_capacity))

    @property
    def stored_min(self) -> float:
        """The smallest stored tree value :math:`\\min_i (|\\delta_i| + \\epsilon)^\\alpha`."""
        return float(self._min_tree.query(0, self._max_capacity))

    def stored_priorities(self, index: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        """The stored tree values :math:`(|\\delta_i| + \\epsilon)^\\alpha` of slots ``index``
        (default: ``0..size-1``, which sum to :attr:`stored_sum`), as float64."""
        slots = np.arange(self._timestamps.size) if index is None else np.asarray(index).reshape(-1)
        return np.asarray(self._sum_tree[slots], dtype=np.float64)

    def stored_minima(self, index: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        """The min-tree's values of slots ``index`` (default ``0..size-1``): equal to
        :meth:`stored_priorities` on written slots, ``inf`` on empty ones."""
        slots = np.arange(self._timestamps.size) if index is None else np.asarray(index).reshape(-1)
        return np.asarray(self._min_tree[slots], dtype=np.float64)

    def feature_sum(self) -> float:
        """:math:`x_2`: the timestamp sum, or the age sum :math:`t\\,n - \\sum_i \\tau_i`."""
        ts = self._timestamps
        return float(FEATURES[self.feature].total(ts, ts.stamp_sum(self.stamp)))

    def _slot_features(self) -> np.ndarray:
        ts = self._timestamps
        return FEATURES[self.feature].per_slot(ts, ts.stamps(self.stamp).astype(np.float64))

    # ----------------------------------------------------------------------------- writes
    def record_insertion(self, index: int | torch.Tensor, stamps: np.ndarray) -> None:
        """Called by :class:`TimestampWriter` with the slots it wrote and their stamps."""
        slots = np.asarray(torch.as_tensor(index).reshape(-1).cpu())
        if slots.size != stamps.size:
            raise ValueError(
                f"record_insertion got {slots.size} indices and {stamps.size} stamps; "
                "the storage must be 1-D (call data.reshape(-1) before extend)."
            )
        self._timestamps.insert(slots, stamps)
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
        written = self._write_priorities(slots, priority, float(priority))
        mean = self.estimator.item_mean  # a new item's fresh priority is unmeasured: the swept mean
        self._measured[slots] = written if mean is None else mean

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
        (the batch's ``"index"``), unedited since (its in-place version counter unchanged),
        skips the range check: it is in range by construction.
        """
        index, priority = torch.as_tensor(index), torch.as_tensor(priority).detach().cpu()
        if index is not self._last_draw or index._version != self._last_draw_version:
            index = index.cpu()
            check_slots(index, self._timestamps.size, "ImpPERSampler")
        highest = check_priority(priority, index.numel())
        slots = index.reshape(-1).numpy()
        self._measured[slots] = self._write_priorities(slots, priority, highest)
        self._timestamps.touch(slots)

    def _write_priorities(self, slots: np.ndarray, priority: torch.Tensor, highest: float) -> np.ndarray:
        """``tree[slot] = (p + eps) ** alpha`` and the running max of the raw ``p`` (TorchRL's
        transform and rule, written with NumPy indices, which the trees take ~10x faster);
        returns the values written."""
        if self._max_priority_within_buffer:  # TorchRL's own bookkeeping of a max that can leave
            PrioritizedSampler.update_priority(self, torch.from_numpy(slots), priority.to(self.dtype))
            return np.asarray(self._sum_tree[slots])
        values = self._transformed(priority.reshape(-1)).numpy()
        if values.size != slots.size:
            values = np.full(slots.size, values[0], dtype=values.dtype)
        self._store(slots, values)
        self.raise_max(highest, slots[int(np.argmax(values))])
        return values

    def _transformed(self, priority: torch.Tensor) -> torch.Tensor:
        """:math:`(p + \\epsilon)^\\alpha` as TorchRL computes it (in the priority's dtype), in the tree's."""
        return torch.pow(priority + self._eps, self._alpha).to(self.dtype)

    def _store(self, slots: np.ndarray, values: np.ndarray) -> None:
        """``values`` into both trees at ``slots`` (the tree's own write)."""
        self._sum_tree[slots] = values
        self._min_tree[slots] = values

    def raise_max(self, highest: float, slot: int) -> None:
        """Raises the running maximum raw priority to ``highest``, written at ``slot``, if larger."""
        current = self._max_priority[0]
        if current is None or highest > current:
            self._max_priority = (torch.tensor(highest, dtype=self.dtype), torch.tensor(int(slot)))

    # ----------------------------------------------------------------------------- sampling
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        """Draws ``batch_size`` slots with probability :math:`p_j` (inverse CDF on the sum-tree)."""
        size = sampleable_size(storage, type(self).__name__)
        if self._state is None:
            self.predict()
        index, stored_probability = self._draw(batch_size, size)
        info = {
            "stored_probability": stored_probability,
            "impper_state": self.state_rows(batch_size),
        }
        self._last_draw = index
        self._last_draw_version = self._last_draw._version
        return self._last_draw, info

    def state_rows(self, batch_size: int) -> torch.Tensor:
        """The ``impper_state`` entry of a batch of ``batch_size``: the current row, expanded."""
        return cast(torch.Tensor, self._state).expand(batch_size, len(IMPPER_STATE_FIELDS))

    def _draw(self, batch_size: int, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The slots drawn and their :math:`p_j` (the tree's own descent)."""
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
        return torch.from_numpy(index), torch.from_numpy(stored / x1)

    # ----------------------------------------------------------------------------- sum model
    def predict(self) -> None:
        """Predicts and smooths :math:`\\tilde Z` and :math:`\\min_q` from the O(1) features
        (eq. 7, 10; :meth:`~torchrl_impper.replay.estimator.FreshSumEstimator.predict`)."""
        n = self._timestamps.size
        self.estimator.predict(
            x1=self.stored_sum,
            x2=self.feature_sum(),
            n=n,
            stored_min=self.stored_min,
            measured_sum=lambda: float(self._measured[:n].sum()),  # O(n): read only on a fallback
        )
        self._publish()

    def fragment_starts(self) -> np.ndarray:
        """First slot of each fragment of the memory as it is now (the rows of the next refit)."""
        return self.estimator.fragment_starts(self._timestamps.size)

    def refit(
        self, td_error: torch.Tensor, index: torch.Tensor | np.ndarray | None = None
    ) -> dict[str, float]:
        """Refits the estimator from a sweep's fresh ``|td_error|``.

        Args:
            td_error: fresh ``|td_error|`` of slots ``0..size-1`` (``index=None``: the whole
                memory, the fragments' sums exact), or of the slots ``index``.
            index: the swept slots of a sub-sampled sweep (no repeats, at least one per
                fragment of :meth:`fragment_starts`; :class:`~torchrl_impper.ImpPERSchedule`
                draws them). Each fragment's fresh sum is estimated as
                :math:`\\frac{n_f}{m_f}` times its swept items' sum
                (:func:`~torchrl_impper.replay.estimator.subsampled_sweep`).

        Refuses a wrong length, a bad index, NaN, inf or negative values before anything
        changes. Returns the estimator's diagnostics (what the sweep measured, the state used
        until now, their errors; ``estimated_*`` keys for a sub-sampled sweep) and the staleness of
        the stored priorities (:func:`~torchrl_impper.replay.staleness.staleness`; TV and KL over
        the swept items).
        """
        n = self._timestamps.size
        fresh = torch.as_tensor(td_error).detach().reshape(-1).cpu().double().numpy()
        if index is None:
            if fresh.size != n or n == 0:
                raise ValueError(
                    f"refit needs one |td_error| per stored item: got {fresh.size} for {n} items."
                )
        else:
            index = np.asarray(torch.as_tensor(index).reshape(-1).cpu())
            check_sweep_index(index, fresh.size, self._timestamps.size)
        if not (fresh.min() >= 0 and fresh.max() < np.inf):
            raise ValueError("refit got a NaN, inf or negative |td_error|; nothing was changed.")
        fresh = (fresh + self._eps) ** self._alpha
        stored, ts = self.stored_priorities(), self._timestamps
        swept = slice(0, n) if index is None else index
        if index is None:
            sweep = full_sweep(stored, self._slot_features(), fresh, self.fragment_starts())
        else:
            sweep = subsampled_sweep(stored, self._slot_features(), fresh, index, self.fragment_starts())
        diagnostics = self.estimator.refit_sweep(sweep)
        diagnostics |= staleness(
            stored[swept],
            fresh,
            age_frames=ts.clock - ts.last_write[:n],
            age_updates=ts.updates - ts.last_write_update[:n],
            replayed=ts.replayed[:n],
        )
        self._measured[swept] = fresh  # the swept items' latest measurement; the rest keep theirs
        self._publish()
        return diagnostics

    def diagnostics(self) -> dict[str, Any]:
        """The current smoothed state, the features and the fallback reason (``None`` if none)."""
        return {
            "predicted_sum": or_nan(self.estimator.predicted_sum),
            "min_q": or_nan(self.estimator.min_q),
            "stored_sum": self.stored_sum,
            "feature_sum": self.feature_sum(),
            "clock": self.clock,
            "size": self._timestamps.size,
            "fallback": self.fallback,
        }

    # ----------------------------------------------------------------------------- persistence
    def _settings(self) -> dict[str, Any]:
        """The options a saved sum model was fitted under; a checkpoint must match them."""
        return {"feature": self.feature, "stamp": self.stamp, **self.estimator.settings()}

    def _impper_state(self) -> dict[str, Any]:
        return {
            "_schema_version": self._IMPPER_SCHEMA_VERSION,
            "settings": self._settings(),
            "timestamps": self._timestamps.state_dict(),
            "measured": self._measured.copy(),
            **self.estimator.state_dict(),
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
        self._measured[:] = state["measured"]
        self.estimator.load_state_dict(state)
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
        torch.save(self._impper_state(), Path(path).absolute() / IMPPER_FILE)

    def loads(self, path: str | Path) -> None:
        state = load_state(Path(path).absolute() / IMPPER_FILE)
        self._check_loadable(state)
        super().loads(path)
        self._load_impper_state(state)

    def __repr__(self) -> str:
        est = self.estimator
        return (
            f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, eps={self._eps}, "
            f"num_fragments={est.num_fragments}, rho_sum={est.rho_sum}, "
            f"rho_min={est.rho_min}, feature={self.feature!r}, stamp={self.stamp!r})"
        )
