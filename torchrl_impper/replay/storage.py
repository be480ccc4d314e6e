"""``GatherStorage``: TorchRL's ``LazyTensorStorage`` with one gather per stored tensor on reads
and one write per stored tensor on writes, keeping only the entries a learner reads.

A sampled batch is ``storage.get(index)`` for a 1-D tensor of slots. TorchRL's
``LazyTensorStorage.get`` first slices the whole TensorDict to its filled length (one view per
stored tensor), then indexes that slice through TensorDict's general ``__getitem__`` (a batch-size
computation and a validated ``set`` per tensor): two passes over every stored tensor, most of a
``rb.sample`` on a small network. This storage answers the same read with one
``torch.index_select`` per stored tensor into a TensorDict built without re-validation (its
tensors already passed TorchRL's checks when they were written), and leaves every other read,
write, checkpoint and the layout to ``LazyTensorStorage``:

* ``get(index)`` with a 1-D integer tensor whose values lie in ``[0, len(storage))``: the gather;
  the result equals ``LazyTensorStorage.get(index)`` key for key, bit for bit, in a new
  TensorDict that shares no memory with the storage;
* any other index (a slice, an int, a negative or out-of-range slot, a multi-dimensional storage,
  a storage holding non-tensor data): ``LazyTensorStorage.get``, which raises or wraps exactly as
  it does.

Writes mirror it: ``set(cursor, data)`` at a writer's 1-D slot tensor, of a plain TensorDict
whose entries are the stored ones (keys, dtypes, item shapes, device), is one
``store[cursor] = value`` per stored tensor with TorchRL's bookkeeping
(:func:`~torchrl_impper._torchrl_compat.write_leaves`), where ``LazyTensorStorage.set`` runs
``TensorDict.__setitem__``'s checks for every entry first (a one-frame batch pays them every
frame); every other write is ``LazyTensorStorage.set``'s.

``exclude`` names entries that are not stored: every key whose own name (its last part) or whose
group (its first part) is listed, at the root and under ``"next"``. The trainers' default
(``configs/replay/base.yaml``) drops what the environment's and the policy's bookkeeping add and
no loss reads: ``episode_reward`` (``RewardSum``; the trainer logs it from the collector's batch
before the write), ``step_count`` (``StepCounter``), ``is_init`` (``InitTracker``, read by the
exploration noise in the environment's TensorDict), the collector's ``traj_ids`` and DQN's
``action_value`` / ``chosen_action_value`` (the loss recomputes both). A loss that reads an
excluded key fails on its first batch with TensorDict's ``KeyError`` naming it; ``exclude=[]``
stores everything.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage

from torchrl_impper._torchrl_compat import storage_data, unchecked_tensordict, write_leaves


class GatherStorage(LazyTensorStorage):
    """:class:`~torchrl.data.LazyTensorStorage` whose reads by a slot tensor gather each stored
    tensor once, and which does not store the entries ``exclude`` names (module docstring).

    Args:
        max_size: the number of slots, and every other argument of ``LazyTensorStorage``.

    Keyword Args:
        exclude: entry names (a key's last part) or groups (its first part) not stored.
    """

    def __init__(self, max_size: int, *args: Any, exclude: Sequence[str] = (), **kwargs: Any) -> None:
        names = list(exclude)
        for name in names:
            if not isinstance(name, str) or not name:
                raise ValueError(f"exclude takes entry names (strings), got {name!r} in {names}.")
        super().__init__(max_size, *args, **kwargs)
        self.exclude = tuple(names)

    def set(self, cursor: Any, data: Any, *, set_cursor: bool = True) -> None:
        pairs = self._write_pairs(cursor, data) if self._leaves() is not None else None
        if pairs is not None and not storage_data(self).is_locked:
            views = self.__dict__["_gather_views"]
            if views is not None and cursor.numel() <= self.max_size:  # distinct slots, as NumPy writes them
                arrays = _as_arrays(pairs, views)
                if arrays is not None:
                    return write_leaves(self, cursor, data, arrays, set_cursor=set_cursor, at=cursor.numpy())
            return write_leaves(self, cursor, data, pairs, set_cursor=set_cursor)
        if self.exclude and is_tensor_collection(data):
            dropped = [key for key in data.keys(include_nested=True, leaves_only=True) if self._drops(key)]
            if dropped:
                data = data.exclude(*dropped)
        return super().set(cursor, data, set_cursor=set_cursor)

    @property
    def writes_through_numpy(self) -> bool:
        """Whether a per-tensor write goes through NumPy views of the stored tensors (every one on
        the CPU, of a dtype NumPy holds); ``False`` before the first write or where one is not."""
        return self._leaves() is not None and self.__dict__["_gather_views"] is not None

    def _drops(self, key: NestedKey) -> bool:
        """Whether ``key`` is not stored: its own name (last part) or its group (first part) is
        in :attr:`exclude`."""
        path = key if isinstance(key, tuple) else (key,)
        return path[-1] in self.exclude or path[0] in self.exclude

    def _write_pairs(self, cursor: Any, data: Any) -> list[tuple[torch.Tensor, torch.Tensor]] | None:
        """``(stored tensor, value)`` for every stored entry where ``data`` at ``cursor`` is a write
        the per-tensor path makes as TorchRL's does (less the excluded entries): a plain TensorDict
        of ``n`` items with exactly the stored entries, each of the stored dtype, device and item
        shape, at a 1-D integer cursor of ``n`` slots in ``[0, max_size)`` (the writers' own);
        ``None`` otherwise. One pass over ``data``'s entries."""
        if type(data) is not TensorDict or data.batch_dims != 1:
            return None
        if not isinstance(cursor, torch.Tensor) or cursor.ndim != 1 or cursor.dtype not in _SLOT_DTYPES:
            return None
        n = cursor.numel()
        if data.batch_size[0] != n or not n:
            return None
        stored = self.__dict__["_gather_by_path"]
        pairs = []
        for key, value in data.items(include_nested=True, leaves_only=True):
            store = stored.get(key if isinstance(key, tuple) else (key,))
            if store is None:
                if self.exclude and self._drops(key):
                    continue
                return None
            if type(value) is not torch.Tensor or value.dtype != store.dtype or value.device != store.device:
                return None
            if value.shape[1:] != store.shape[1:]:
                return None
            pairs.append((store, value))
        if len(pairs) != len(stored):
            return None
        low, high = torch.aminmax(cursor)
        return pairs if 0 <= int(low) and int(high) < self.max_size else None

    def get(self, index: Any) -> Any:
        leaves = self._leaves()
        if leaves is None or not _slot_tensor(index, len(self)):
            return super().get(index)
        return _tree(leaves, index, torch.Size([index.numel()]))

    def _leaves(self) -> list[tuple[tuple[str, ...], torch.Tensor]] | None:
        """``(path, tensor)`` of every stored tensor, cached while the storage keeps its TensorDict
        (``load_state_dict`` and ``loads`` may replace it); ``None`` where the gather does not apply."""
        storage: Any = self._storage if self.initialized else None
        cached = self.__dict__.get("_gather_leaves")
        if cached is not None and cached[0] is storage:
            return cached[1]
        leaves = None
        if is_tensor_collection(storage) and storage.batch_dims == 1:
            items = list(storage.items(include_nested=True, leaves_only=True))
            if all(type(value) is torch.Tensor for _, value in items):
                leaves = [(key if isinstance(key, tuple) else (key,), value) for key, value in items]
        self.__dict__["_gather_leaves"] = (storage, leaves)
        self.__dict__["_gather_by_path"] = dict(leaves or ())
        self.__dict__["_gather_views"] = _numpy_views([value for _, value in leaves or ()])
        return leaves


_SLOT_DTYPES = (torch.int64, torch.int32)


def _numpy_views(stored: list[torch.Tensor]) -> dict[int, np.ndarray] | None:
    """NumPy views of the stored tensors (by ``id``), where every one has one: a CPU tensor of a
    dtype NumPy holds (not ``bfloat16``). A write through them is NumPy's indexed assignment, a
    plain copy of the same bytes, without torch's dispatch per tensor."""
    if not stored or any(store.device.type != "cpu" or store.requires_grad for store in stored):
        return None
    try:
        return {id(store): store.numpy() for store in stored}
    except TypeError:  # a dtype NumPy has no type for
        return None


def _as_arrays(
    pairs: list[tuple[torch.Tensor, torch.Tensor]], views: dict[int, np.ndarray]
) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """``pairs`` as (stored view, value) NumPy arrays, or ``None`` where a value is not plain
    (it needs a gradient, or carries a lazy negation or conjugation)."""
    arrays = []
    for store, value in pairs:
        if value.requires_grad or value.is_neg() or value.is_conj():
            return None
        arrays.append((views[id(store)], value.numpy()))
    return arrays


def _slot_tensor(index: Any, size: int) -> bool:
    if not isinstance(index, torch.Tensor) or index.ndim != 1 or index.dtype not in _SLOT_DTYPES:
        return False
    if not index.numel():
        return False
    low, high = torch.aminmax(index)
    return 0 <= int(low) and int(high) < size


def _tree(
    leaves: list[tuple[tuple[str, ...], torch.Tensor]], index: torch.Tensor, batch: torch.Size
) -> TensorDictBase:
    root: dict[str, Any] = {}
    for path, value in leaves:
        node = root
        for name in path[:-1]:
            node = node.setdefault(name, {})
        node[path[-1]] = torch.index_select(value, 0, index)
    return unchecked_tensordict(root, batch)
