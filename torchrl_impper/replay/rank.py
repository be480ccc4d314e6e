"""Rank-based PER (Schaul et al., 2016, section 3.3) as a TorchRL sampler.

Items are ranked by their stored :math:`|\\delta|` (rank 1 the largest) and item :math:`i` is
drawn with

.. math::  P(i) = \\frac{\\operatorname{rank}(i)^{-\\alpha}}{Z_N}, \\qquad
           Z_N = \\sum_{k=1}^{N} k^{-\\alpha},

a law that depends on the priorities' order only, not on their scale.

**The ordering.** Keeping an exact sort under every priority update costs O(N) a step, so the
ranks are exact only at a *re-sort*, as Schaul et al.'s heap is re-sorted now and then. At a
re-sort every stored item gets its place in the sort (ties by slot, the lower first), so the
ranks are the permutation :math:`1..N` and the law is exactly :math:`\\operatorname{rank}^{-\\alpha}
/ Z_N`. Between re-sorts, an item whose priority is updated to :math:`x` gets the rank
:math:`1 + \\#\\{i : |\\delta_i| > x\\}` among the stored priorities *as they were at the last
re-sort* (one binary search), and a new item gets rank 1 (PER's rule: a new item is replayed
soon); the other items keep theirs. A re-sort runs once the priority writes since the last one
(updates and insertions) reach ``resort_after`` times the memory's size, so its
:math:`O(N \\log N)` is spread over :math:`\\ge N` writes: :math:`O(\\log N)` a write, as the
sum-tree's.

**The draw.** The weights :math:`r_i^{-\\alpha}` sit in TorchRL's sum-tree, one leaf per item,
leaves in the order of the last re-sort (new items after them). A batch of :math:`B` takes one
draw from each of :math:`B` segments of equal mass of that tree, Schaul et al.'s stratified
sampling: one item from each rank band, highest to lowest. What is drawn is exactly

.. math::  p_j = \\frac{r_j^{-\\alpha}}{\\sum_i r_i^{-\\alpha}}

per draw (the segments' mixture), which the sampler writes into the batch as
``stored_probability``, with TorchRL's weight ``priority_weight`` :math:`(p_j / \\min_i p_i)^{-\\beta}`.
Right after a re-sort :math:`\\sum_i r_i^{-\\alpha} = Z_N`; between re-sorts the tree's root is
the exact normaliser of the ranks as they stand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
    sampleable_size,
)
from torchrl_impper.replay.staleness import staleness
from torchrl_impper.replay.state_file import load_state


def _check_resort_after(value: float) -> float:
    if isinstance(value, bool) or not (value > 0 and np.isfinite(value)):
        raise ValueError(
            f"resort_after must be a finite number > 0, got resort_after={value!r}: 1 re-sorts once "
            "the writes since the last sort number the memory's size."
        )
    return float(value)


class RankBasedSampler(PrioritizedSampler):
    """Rank-based prioritized sampler: :math:`P(i) \\propto \\operatorname{rank}(i)^{-\\alpha}`.

    A :class:`~torchrl.data.PrioritizedSampler` subclass, so TorchRL's buffers route
    ``update_priority`` and ``update_tensordict_priority`` to it; any writer works. The module
    docstring gives the ordering and the draw.

    Args:
        max_capacity: memory size.
        alpha: rank exponent :math:`\\alpha \\ge 0` (Schaul et al.: 0.7 for rank-based).
        beta: importance exponent :math:`\\beta \\in [0, 1]` of ``priority_weight`` (anneal it
            with TorchRL's :class:`~torchrl.data.replay_buffers.LinearScheduler` on ``"beta"``).
        eps: unused by the ranks (they need no offset); kept so that the scheme configs pass
            every prioritized sampler the same fields. Must be finite and > 0.

    Keyword Args:
        resort_after: re-sort once the priority writes since the last sort number
            ``resort_after`` times the memory's size (default 1).
        reduction: as :class:`~torchrl.data.PrioritizedSampler`: how TorchRL's buffer reduces an
            item's several priorities (e.g. per time step) to one.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8),
        ...     sampler=RankBasedSampler(8, alpha=1.0, beta=0.5), batch_size=4)
        >>> _ = rb.extend(TensorDict(obs=torch.arange(4.0), batch_size=[4]))
        >>> rb.update_priority(torch.arange(4), torch.tensor([0.1, 3.0, 2.0, 0.5]))
        >>> rb.sampler.resort()
        >>> rb.sampler.ranks().tolist()                    # |d| = 3 is rank 1
        [4, 1, 2, 3]
        >>> round(float(rb.sampler.stored_sum), 4)         # Z_4 = 1 + 1/2 + 1/3 + 1/4
        2.0833
    """

    _RANK_SCHEMA_VERSION = 1

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        *,
        resort_after: float = 1.0,
        reduction: str = "max",
    ) -> None:
        max_capacity = check_positive_int("max_capacity", max_capacity)
        alpha, beta, eps = check_alpha(alpha), check_beta(beta), check_eps(eps)
        self.resort_after = _check_resort_after(resort_after)
        super().__init__(max_capacity, alpha, beta, eps, dtype=torch.float64, reduction=reduction)
        self._reset_ranks()

    # ----------------------------------------------------------------------------- state
    def _reset_ranks(self) -> None:
        capacity = self._max_capacity
        self._key = np.zeros(capacity)  # each slot's stored |d|
        self._rank = np.zeros(capacity, dtype=np.int64)  # its rank (0: not written)
        self._leaf = np.full(capacity, -1, dtype=np.int64)  # its leaf in the trees
        self._slot = np.zeros(capacity, dtype=np.int64)  # each leaf's slot (the inverse)
        self._leaves = 0  # leaves in use (= written slots)
        self._sorted = np.zeros(0)  # -|d| of the last re-sort, ascending (the ranks' reference)
        self._writes = 0  # priority writes since the last re-sort
        self._max_key = 1.0  # the running max |d|: a new item's stored priority (PER's rule)
        self._weights = self._rank_weights()

    def _rank_weights(self) -> np.ndarray:
        """:math:`r^{-\\alpha}` at ``r - 1`` for the ranks :math:`r = 1..` capacity + 1 (an update
        ranks at most one past the last re-sort's items)."""
        return np.arange(1, self._max_capacity + 2.0) ** -self._alpha

    def _empty(self) -> None:
        super()._empty()
        self._reset_ranks()

    @property
    def alpha(self) -> float:
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        """Rewrites every weight :math:`r_i^{-\\alpha}`; the ranks are unchanged."""
        self._alpha = check_alpha(value)
        self._weights = self._rank_weights()
        self._write_leaves(np.arange(self._max_capacity)[self._rank > 0])

    @property
    def beta(self) -> float:
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = check_beta(float(value))

    @property
    def size(self) -> int:
        """The written slots :math:`N`."""
        return self._leaves

    @property
    def stored_sum(self) -> float:
        """:math:`\\sum_i r_i^{-\\alpha}`, the sum-tree root (:math:`Z_N` right after a re-sort)."""
        return float(self._sum_tree.query(0, self._max_capacity))

    def ranks(self) -> np.ndarray:
        """The ranks the slots ``0..N-1`` are drawn with (int64)."""
        return self._rank[: self._leaves].copy()

    def stored_keys(self) -> np.ndarray:
        """The stored :math:`|\\delta|` of the slots ``0..N-1`` (float64)."""
        return self._key[: self._leaves].copy()

    def _write_leaves(self, slots: np.ndarray) -> None:
        leaves = self._leaf[slots]
        weights = self._weights[self._rank[slots] - 1]
        self._sum_tree[leaves] = weights
        self._min_tree[leaves] = weights

    # ----------------------------------------------------------------------------- writes
    def resort(self) -> None:
        """Ranks every stored item by its stored :math:`|\\delta|` (ties: the lower slot first)
        and lays the tree's leaves out in that order.

        A :math:`|\\delta| \\ge 0` (``+ 0.0`` turns a -0.0 into 0.0) orders as its bits read as an
        int64, so a stable sort of the negated bits is the stable sort of :math:`-|\\delta|`, ties
        and all, and torch's stable int64 sort is several times faster than NumPy's stable float
        sort (docs/benchmarks.md, the rank samplers' cost)."""
        n = self._leaves
        bits = torch.from_numpy(self._key[:n] + 0.0).view(torch.int64)
        order = torch.sort(-bits, stable=True).indices.numpy()
        self._rank[order] = np.arange(1, n + 1)
        self._leaf[order] = np.arange(n)
        self._slot[:n] = order
        self._sorted = -self._key[order]
        leaves = np.arange(n)  # leaf k now holds rank k + 1
        self._sum_tree[leaves] = self._min_tree[leaves] = self._weights[:n]
        self._writes = 0

    def _wrote(self, count: int) -> None:
        self._writes += count
        if self._writes >= self.resort_after * self._leaves:
            self.resort()

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        """New items: the running max :math:`|\\delta|` and rank 1; new slots get the next leaves."""
        slots = np.asarray(torch.as_tensor(index).reshape(-1).cpu())
        fresh = np.unique(slots[self._leaf[slots] < 0])  # slots written for the first time
        self._leaf[fresh] = np.arange(self._leaves, self._leaves + fresh.size)
        self._slot[self._leaves : self._leaves + fresh.size] = fresh
        self._leaves += fresh.size
        self._key[slots] = self._max_key
        self._rank[slots] = 1
        self._write_leaves(slots)
        self._wrote(slots.size)

    def _rank_against_sort(self, keys: np.ndarray) -> np.ndarray:
        """:math:`1 + \\#\\{i : |\\delta_i| > x\\}` over the last re-sort's stored priorities."""
        return np.searchsorted(self._sorted, -keys, side="left") + 1

    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Stores the raw priorities :math:`|\\delta|` and ranks them against the last re-sort.

        Refuses, with nothing changed, an index outside the stored items and a NaN, inf or
        negative priority (:func:`~torchrl_impper.replay.checks.check_priority`).
        """
        index = torch.as_tensor(index).cpu()
        priority = torch.as_tensor(priority).detach().cpu()
        check_slots(index, self._leaves, type(self).__name__)
        highest = check_priority(priority, index.numel())
        slots = index.reshape(-1).numpy()
        keys = priority.double().reshape(-1).numpy()
        if keys.size != slots.size:
            keys = np.full(slots.size, keys[0])
        self._store(slots, keys, self._rank_against_sort(keys), highest)

    def _store(self, slots: np.ndarray, keys: np.ndarray, ranks: np.ndarray, highest: float) -> None:
        """Writes checked priorities ``keys`` of ``slots`` with their ranks against the last
        re-sort (``highest``: their largest)."""
        self._key[slots] = keys
        self._rank[slots] = ranks
        self._write_leaves(slots)
        self._max_key = max(self._max_key, highest)
        self._wrote(slots.size)

    def rank_staleness(self, fresh: np.ndarray | torch.Tensor) -> dict[str, float]:
        """How stale the ranks are, given the fresh :math:`|\\tilde\\delta|` of slots ``0..N-1``:
        ``tv_distance`` and ``kl_real_stored`` between the law drawn from and the fresh law
        :math:`\\operatorname{rank}_{\\text{fresh}}^{-\\alpha} / Z_N`
        (:func:`~torchrl_impper.replay.staleness.staleness`), and ``rank_correlation``,
        Spearman's correlation of the stored and the fresh ranks."""
        fresh = np.asarray(torch.as_tensor(fresh).double())
        n = self._leaves
        fresh_rank = np.empty(n)
        fresh_rank[np.argsort(-fresh, kind="stable")] = np.arange(1, n + 1)
        stored_rank = self._rank[:n].astype(np.float64)
        out = staleness(stored_rank**-self._alpha, fresh_rank**-self._alpha)
        correlated = n > 1 and stored_rank.std() > 0
        out["rank_correlation"] = float(np.corrcoef(stored_rank, fresh_rank)[0, 1]) if correlated else 1.0
        return out

    # ----------------------------------------------------------------------------- sampling
    def _draw(self, storage: Storage, batch_size: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Slots drawn one per segment of equal mass, their weights and the tree's root."""
        size = sampleable_size(storage, type(self).__name__)
        if size != self._leaves:
            raise RuntimeError(
                f"{type(self).__name__} holds {self._leaves} items, the storage {size}: build the "
                "buffer with this sampler from the start (it learns of items through mark_update)."
            )
        tree = self._sum_tree
        root = tree.query(0, self._max_capacity)
        if self._rng is None:
            uniform = np.random.uniform(size=batch_size)
        else:
            uniform = torch.rand(batch_size, generator=self._rng).numpy()
        mass = (np.arange(batch_size) + uniform) * (root / batch_size)
        leaf = np.minimum(np.asarray(tree.scan_lower_bound(mass)), size - 1)
        return self._slot[leaf], np.asarray(tree[leaf], dtype=np.float64), root

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        drawn, weights, root = self._draw(storage, batch_size)
        lowest = self._min_tree.query(0, self._max_capacity)
        info = {
            "stored_probability": torch.from_numpy(weights / root),
            "priority_weight": torch.from_numpy((weights / lowest) ** -self._beta),
        }
        return torch.from_numpy(drawn), info

    # ----------------------------------------------------------------------------- persistence
    def _rank_state(self) -> dict[str, Any]:
        return {
            "_schema_version": self._RANK_SCHEMA_VERSION,
            "capacity": self._max_capacity,
            "alpha": self._alpha,
            "beta": self._beta,
            "resort_after": self.resort_after,
            "key": self._key.copy(),
            "rank": self._rank.copy(),
            "leaf": self._leaf.copy(),
            "slot": self._slot.copy(),
            "leaves": self._leaves,
            "sorted": self._sorted.copy(),
            "writes": self._writes,
            "max_key": self._max_key,
            "rng": None if self._rng is None else self._rng.get_state(),
        }

    def _load_rank_state(self, state: dict[str, Any]) -> None:
        """Refuses a state of another schema or capacity before anything loads; the trees are
        rebuilt from the ranks."""
        version = state.get("_schema_version")
        if version != self._RANK_SCHEMA_VERSION:
            raise ValueError(
                f"{type(self).__name__} state has schema version {version}, this code reads "
                f"{self._RANK_SCHEMA_VERSION}: load it with the torchrl-impper that wrote it."
            )
        if state["capacity"] != self._max_capacity:
            raise ValueError(
                f"the checkpoint holds {state['capacity']} slots, this sampler {self._max_capacity}: "
                "build the sampler with the checkpoint's capacity."
            )
        self._empty()  # empty trees; every field is overwritten next
        self._alpha, self._beta, self.resort_after = state["alpha"], state["beta"], state["resort_after"]
        self._weights = self._rank_weights()  # for the checkpoint's alpha, not the constructor's
        self._key[:], self._rank[:], self._leaf[:] = state["key"], state["rank"], state["leaf"]
        self._slot[:] = state["slot"]
        self._leaves, self._writes = int(state["leaves"]), int(state["writes"])
        self._sorted, self._max_key = np.array(state["sorted"]), float(state["max_key"])
        self._write_leaves(np.flatnonzero(self._rank > 0))
        if state["rng"] is not None and self._rng is not None:
            self._rng.set_state(state["rng"])

    def state_dict(self) -> dict[str, Any]:
        return {"rank": self._rank_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._load_rank_state(state_dict["rank"])

    def dumps(self, path: str | Path) -> None:
        path = Path(path).absolute()
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / "rank_sampler.pt")

    def loads(self, path: str | Path) -> None:
        state = load_state(Path(path).absolute() / "rank_sampler.pt")
        self.load_state_dict(state)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, resort_after={self.resort_after})"
        )
