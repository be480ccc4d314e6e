"""Imp-PER for rank-based PER: the estimate of each sampled item's *fresh* rank.

Under rank-based PER (:class:`~torchrl_impper.replay.rank.RankBasedSampler`) the real
distribution is :math:`q_j = \\operatorname{rank}_{\\text{fresh}}(j)^{-\\alpha} / Z_N`, where
:math:`\\operatorname{rank}_{\\text{fresh}}(j) = 1 + \\#\\{i : |\\tilde\\delta_i| > |\\tilde\\delta_j|\\}`
counts the memory's items whose *fresh* error is larger. The normaliser needs no model:
:math:`Z_N = \\sum_{k=1}^N k^{-\\alpha}` is known from the size, and so is
:math:`\\min_q = N^{-\\alpha} / Z_N` (rank :math:`N`). What goes stale is the rank, which only a
sweep of the memory knows.

**The estimate** (docs/method.md, "Rank-based Imp-PER", derives it and its bias). Every K steps a
sweep measures the fresh :math:`|\\tilde\\delta|` of every stored item (or of a uniform random
subset, ``sweep_fraction < 1``) and keeps its empirical survival function
:math:`\\hat S(x) = \\#\\{i \\in \\text{swept} : |\\tilde\\delta_i| > x\\} / n_s` as a sketch of
``sketch_size`` points: the swept errors at the sorted places :math:`g_k` spaced geometrically
from 1 to :math:`n_s` (dense among the top ranks, where :math:`k^{-\\alpha}` changes fastest).
A sampled item with fresh error :math:`x` (known in the loss pass) gets

.. math::  \\widehat{\\operatorname{rank}}(x) = \\operatorname{clip}\\big(1 + N \\hat S(x),\\ 1,\\ N\\big),

with :math:`\\hat S` interpolated linearly between the sketch's points and :math:`N` the memory's
size now. The sampler publishes the sketch as ranks for the current :math:`N` in every batch
(``rank_sketch``, ``[2, sketch_size]``: the errors ascending, their estimated ranks), so the loss
(``ImpPERLoss(correction="impper_rank")``) needs nothing but the batch. Before the first sweep
the sketch is built from the stored errors instead (:attr:`RankImpPERSampler.fallback`).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay.checks import check_positive_int, check_sweep_index
from torchrl_impper.replay.rank import RankBasedSampler
from torchrl_impper.replay.sampler import IMPPER_STATE_FIELDS


def survival_sketch(errors: np.ndarray, sketch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The sketch of a sweep's errors: ``(values, above)``, ``sketch_size`` points each.

    ``values`` are the errors at the sorted places :math:`g_k` (descending order; every place
    :math:`1..n` when ``sketch_size >= n``, else places spaced geometrically from 1 to :math:`n`,
    deduplicated; padded by repeating the last), ascending; ``above`` the fraction of the errors
    ranked before each, :math:`(g_k - 1) / n`.

    Examples:
        >>> values, above = survival_sketch(np.array([0.5, 4.0, 1.0, 2.0]), 4)
        >>> values.tolist(), above.tolist()
        ([0.5, 1.0, 2.0, 4.0], [0.75, 0.5, 0.25, 0.0])
    """
    n = errors.size
    ordered = np.sort(errors)[::-1]
    if sketch_size >= n:
        places = np.arange(1, n + 1)
    else:
        places = np.unique(np.rint(np.geomspace(1, n, sketch_size)).astype(np.int64))
    places = np.concatenate([places, np.full(sketch_size - places.size, places[-1])])
    return ordered[places - 1][::-1].copy(), ((places - 1) / n)[::-1].copy()


def sketch_ranks(abs_td_error: torch.Tensor, sketch: torch.Tensor) -> torch.Tensor:
    """:math:`\\widehat{\\operatorname{rank}}(x)` of each fresh error from a published sketch
    ``[2, K]`` (errors ascending, their ranks): linear interpolation, flat beyond the ends.

    Examples:
        >>> sketch = torch.tensor([[1.0, 2.0, 4.0], [5.0, 3.0, 1.0]])
        >>> sketch_ranks(torch.tensor([0.5, 1.0, 3.0, 9.0]), sketch).tolist()
        [5.0, 5.0, 2.0, 1.0]
    """
    values, ranks = sketch[0], sketch[1]
    x = abs_td_error.to(values.dtype)
    upper = torch.searchsorted(values, x).clamp(1, values.numel() - 1)
    x0, x1 = values[upper - 1], values[upper]
    span = x1 - x0
    t = torch.where(span > 0, (x - x0) / torch.where(span > 0, span, 1.0), 1.0).clamp(0.0, 1.0)
    return torch.lerp(ranks[upper - 1], ranks[upper], t)


class RankImpPERSampler(RankBasedSampler):
    """Rank-based PER plus what the loss needs to correct for stale ranks.

    Draws as :class:`~torchrl_impper.replay.rank.RankBasedSampler` and writes into every batch
    ``stored_probability`` (:math:`p_j`), ``impper_state`` (the columns of
    :data:`~torchrl_impper.replay.sampler.IMPPER_STATE_FIELDS`: :math:`Z_N`, :math:`\\min_q =
    N^{-\\alpha} / Z_N`, :math:`\\alpha`, :math:`\\epsilon`, :math:`\\beta`, all exact) and
    ``rank_sketch``. Call :class:`~torchrl_impper.ImpPERSchedule` once a step: its sweeps
    (every ``refit_every`` steps) call :meth:`refit`; its predictions are not needed
    (:meth:`predict` does nothing: :math:`Z_N` is exact).

    Args:
        max_capacity, alpha, beta, eps, resort_after, reduction: as
            :class:`~torchrl_impper.replay.rank.RankBasedSampler`.

    Keyword Args:
        sketch_size: points of the sweep's survival sketch (default 128: at :math:`N = 10^5`
            neighbouring places differ by 9.4%).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10),
        ...     sampler=RankImpPERSampler(10, alpha=1.0, beta=0.5), batch_size=2)
        >>> _ = rb.extend(TensorDict(obs=torch.arange(4.0), batch_size=[4]))
        >>> rb.sampler.refit(torch.tensor([0.1, 3.0, 2.0, 0.5]))["swept"]
        4.0
        >>> sketch_ranks(torch.tensor([2.0, 0.1]), rb.sampler.sketch()).tolist()
        [2.0, 4.0]
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        *,
        resort_after: float = 1.0,
        reduction: str = "max",
        sketch_size: int = 128,
    ) -> None:
        self.sketch_size = check_positive_int("sketch_size", sketch_size)
        if self.sketch_size < 2:
            raise ValueError(f"sketch_size must be >= 2, got sketch_size={sketch_size}.")
        super().__init__(max_capacity, alpha, beta, eps, resort_after=resort_after, reduction=reduction)
        self._harmonic = self._harmonic_numbers()

    def _harmonic_numbers(self) -> np.ndarray:
        """:math:`Z_n = \\sum_{k \\le n} k^{-\\alpha}` for :math:`n = 0..` capacity."""
        return np.concatenate([[0.0], np.cumsum(self._weights[: self._max_capacity])])

    def _reset_ranks(self) -> None:
        super()._reset_ranks()
        self._swept: tuple[np.ndarray, np.ndarray] | None = None  # the last sweep's sketch
        self._published: tuple[tuple[int, int], torch.Tensor] | None = None  # (size, version), sketch
        self._version = 0  # bumped by every sweep and re-sort: what the published sketch depends on

    def resort(self) -> None:
        super().resort()
        self._version += 1

    # mypy types a property taken off its class as a function (python/mypy#5936, #16426): false positives
    @RankBasedSampler.alpha.setter  # type: ignore[attr-defined]
    def alpha(self, value: float) -> None:
        RankBasedSampler.alpha.fset(self, value)  # type: ignore[attr-defined]
        self._harmonic = self._harmonic_numbers()

    @property
    def fallback(self) -> str | None:
        """Why the ranks are not estimated from a sweep (``None``: they are)."""
        return "no sweep yet: ranked among the stored errors" if self._swept is None else None

    def normaliser(self) -> float:
        """:math:`Z_N` for the memory's size now."""
        return float(self._harmonic[self._leaves])

    def sketch(self) -> torch.Tensor:
        """The published sketch ``[2, sketch_size]``: fresh errors ascending, their estimated ranks
        :math:`\\operatorname{clip}(1 + N \\hat S, 1, N)` for the size :math:`N` now. A new tensor
        whenever the size, a sweep or a re-sort changes it (batches handed out keep theirs), else
        the same one."""
        n = self._leaves
        if self._published is not None and self._published[0] == (n, self._version):
            return self._published[1]
        if self._swept is None and not self._sorted.size:  # no sort yet: the stored errors as
            values, above = survival_sketch(self._key[:n], self.sketch_size)  # they are, not cached
            return torch.from_numpy(np.stack([values, np.clip(1.0 + n * above, 1.0, n)]))
        if self._swept is None:  # the stored errors of the last re-sort
            values, above = survival_sketch(-self._sorted, self.sketch_size)
        else:
            values, above = self._swept
        ranks = np.clip(1.0 + n * above, 1.0, n)
        sketch = torch.from_numpy(np.stack([values, ranks]))
        self._published = ((n, self._version), sketch)
        return sketch

    def predict(self) -> None:
        """Nothing to predict: :math:`Z_N` and :math:`\\min_q` are exact (kept for
        :class:`~torchrl_impper.ImpPERSchedule`, which calls it every ``predict_every`` steps)."""

    def fragment_starts(self) -> np.ndarray:
        """One fragment, the whole memory: a sub-sampled sweep draws a uniform subset of it."""
        return np.zeros(1, dtype=np.int64)

    def refit(
        self, td_error: torch.Tensor, index: torch.Tensor | np.ndarray | None = None
    ) -> dict[str, float]:
        """Keeps the sketch of a sweep's fresh ``|td_error|``: of slots ``0..N-1``, or of the slots
        ``index`` (a uniform random subset without repeats). Refuses a wrong length, a bad index,
        NaN, inf or negative values before anything changes.

        Returns ``swept`` and, for a whole-memory sweep, the staleness of the stored law against
        the fresh one over the memory (``tv_distance``, ``kl_real_stored``) and
        ``rank_correlation``, Spearman's correlation between the stored and the fresh ranks.
        """
        n = self._leaves
        fresh = torch.as_tensor(td_error).detach().reshape(-1).cpu().double().numpy()
        if index is None:
            if fresh.size != n or n == 0:
                raise ValueError(
                    f"refit needs one |td_error| per stored item: got {fresh.size} for {n} items."
                )
        else:
            check_sweep_index(np.asarray(torch.as_tensor(index).reshape(-1).cpu()), fresh.size, n)
        if not (fresh.min() >= 0 and fresh.max() < np.inf):
            raise ValueError("refit got a NaN, inf or negative |td_error|; nothing was changed.")
        self._swept = survival_sketch(fresh, self.sketch_size)
        self._version += 1
        out = {"swept": float(fresh.size)}
        if index is None:
            out |= self.rank_staleness(fresh)
        return out

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        drawn, weights, root = self._draw(storage, batch_size)
        z = self.normaliser()
        n = self._leaves
        state = np.array([z, n**-self._alpha / z, self._alpha, self._eps, self._beta])
        info = {
            "stored_probability": torch.from_numpy(weights / root),
            "impper_state": torch.from_numpy(state).expand(batch_size, len(IMPPER_STATE_FIELDS)),
            "rank_sketch": self.sketch().expand(batch_size, 2, self.sketch_size),
        }
        return torch.from_numpy(drawn), info

    def _rank_state(self) -> dict[str, Any]:
        swept = None if self._swept is None else tuple(a.copy() for a in self._swept)
        return {**super()._rank_state(), "sketch_size": self.sketch_size, "swept": swept}

    def _load_rank_state(self, state: dict[str, Any]) -> None:
        if state.get("sketch_size") != self.sketch_size:
            raise ValueError(
                f"the checkpoint's sketch has {state.get('sketch_size')} points, this sampler "
                f"{self.sketch_size}: build the sampler with the checkpoint's sketch_size."
            )
        super()._load_rank_state(state)
        self._harmonic = self._harmonic_numbers()
        swept = None if state["swept"] is None else tuple(np.array(a) for a in state["swept"])
        self._swept = cast("tuple[np.ndarray, np.ndarray] | None", swept)  # the saved pair
        self._published, self._version = None, self._version + 1

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, sketch_size={self.sketch_size})"
