"""Imp-PER's sampler on the tensor sum tree (:mod:`~torchrl_impper.replay.sum_tree`).

:class:`TensorImpPERSampler` is :class:`~torchrl_impper.ImpPERSampler` (a subclass: the same
timestamps, fresh-sum estimator, sweeps, ``impper_state`` and checks) whose two C++ segment
trees are one :class:`~torchrl_impper.replay.sum_tree.TensorSumTree`, so that
:class:`~torchrl_impper.FusedReplayStep` draws and writes it inside the learner's compiled step.
It draws ImpPERSampler's law, item ``j`` with the stored probability

.. math::  p_j = \\frac{(|\\delta_j| + \\epsilon)^\\alpha}{x_1}, \\qquad x_1 = s_1 \\ \\text{(the root)},

by the tree's descent (:func:`~torchrl_impper.replay.sum_tree.find_leaves`) on uniforms from the
buffer's generator or torch's global RNG (``ImpPERSampler`` on its own uses NumPy's global RNG, as
TorchRL does); :math:`p_j` is handed over in the default float type, as ``ImpPERSampler``'s
float32 tree gives it. What only TorchRL's trees do is not offered: ``reduction`` other than
``"max"`` and ``max_priority_within_buffer``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from torchrl_impper.replay.sampler import IMPPER_FILE, IMPPER_STATE_FIELDS, ImpPERSampler
from torchrl_impper.replay.state_file import load_state
from torchrl_impper.replay.sum_tree import TensorSumTree, compiled, find_leaves, write_leaf, write_leaves
from torchrl_impper.replay.tensor_sampler import STATE_FILE, OnTensorTree, tree_file_state


def draw_stored(sums: torch.Tensor, uniform: torch.Tensor, depth: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Slots drawn with probability :math:`p_j` from uniforms in :math:`[0, 1)`, and their
    :math:`p_j` in the default float type.

    >>> sums = torch.tensor([0.0, 4.0, 1.0, 3.0, 1.0, 0.0, 2.0, 1.0], dtype=torch.float64)
    >>> slot, p = draw_stored(sums, torch.tensor([0.1, 0.5], dtype=torch.float64), 2)
    >>> slot.tolist(), p.tolist()
    ([0, 2], [0.25, 0.5])
    """
    slot = find_leaves(sums, uniform * sums[1], depth)
    return slot, (sums[slot + (1 << depth)] / sums[1]).to(torch.get_default_dtype())


class TensorImpPERSampler(OnTensorTree, ImpPERSampler):
    """:class:`~torchrl_impper.ImpPERSampler` on a tensor sum tree.

    Args:
        max_capacity, alpha, beta, eps: as :class:`~torchrl_impper.ImpPERSampler`.

    Keyword Args:
        num_fragments, rho_sum, rho_min, feature, stamp, history: as
            :class:`~torchrl_impper.ImpPERSampler`.
        dtype: the tree's float type (float64 by default).
        compile: run the writes of :meth:`update_priority` and of new items through
            ``torch.compile`` (the draw in a buffer's ``sample`` stays eager; inside
            :class:`~torchrl_impper.FusedReplayStep` both run in its graph).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_impper import TimestampWriter
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), sampler=TensorImpPERSampler(100, alpha=0.6, beta=0.4),
        ...     writer=TimestampWriter(), batch_size=8)
        >>> _ = rb.extend(TensorDict(obs=torch.randn(50, 3), batch_size=[50]))
        >>> batch = rb.sample()
        >>> batch["stored_probability"].shape, round(float(batch["stored_probability"][0]), 6)
        (torch.Size([8]), 0.02)
    """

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
        dtype: torch.dtype = torch.float64,
        compile: bool = False,
    ) -> None:
        self.compiled = compile
        self._write_leaves = compiled(write_leaves) if compile else write_leaves
        super().__init__(
            max_capacity,
            alpha,
            beta,
            eps,
            num_fragments=num_fragments,
            rho_sum=rho_sum,
            rho_min=rho_min,
            feature=feature,
            stamp=stamp,
            history=history,
            dtype=dtype,
        )

    def _init(self) -> None:
        """A new, empty tree (TorchRL's ``_init`` builds its C++ trees here)."""
        self.tree = TensorSumTree(self._max_capacity, dtype=self.dtype)
        self._max_priority = (None, None)

    # ----------------------------------------------------------------------------- the tree
    def _transformed(self, priority: torch.Tensor) -> torch.Tensor:
        """:math:`(p + \\epsilon)^\\alpha` in the tree's dtype, as the fused step's write computes it."""
        return torch.pow(priority.to(self.dtype) + self._eps, self._alpha)

    def _store(self, slots: np.ndarray, values: np.ndarray) -> None:
        tree = self.tree
        if slots.size == 1 and tree.sums.device.type == "cpu":  # a one-frame batch's new item
            write_leaf(tree.sums, tree.mins, int(slots[0]), float(values[0]), tree.depth)
            return
        self._write_leaves(
            tree.sums, tree.mins, torch.from_numpy(slots), torch.from_numpy(values), tree.depth
        )

    def _draw(self, batch_size: int, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.tree.total() > 0:
            raise RuntimeError(f"the stored priorities sum to {self.tree.total()}: nothing can be drawn")
        return draw_stored(self.tree.sums, self.uniforms(batch_size), self.tree.depth)

    # ----------------------------------------------------------------------------- in a graph
    def graph_inputs(self) -> tuple[torch.Tensor, ...]:
        """The tensors :meth:`graph_draw` reads besides the tree: the ``impper_state`` row
        (predicted first, as :meth:`sample` does, if nothing has been)."""
        if self._state is None:
            self.predict()
        return (cast(torch.Tensor, self._state),)

    def graph_draw(
        self, sums: torch.Tensor, mins: torch.Tensor, uniform: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """:meth:`sample`'s draw and entries as tensor code (for a compiled step to inline)."""
        slot, stored_probability = draw_stored(sums, uniform, self.tree.depth)
        rows = state.expand(uniform.numel(), len(IMPPER_STATE_FIELDS))
        return slot, {"stored_probability": stored_probability, "impper_state": rows}

    def record_write(self, slot: torch.Tensor, values: torch.Tensor, highest: float, top: int) -> None:
        """What :meth:`update_priority` does besides the tree, for a step that wrote ``values``
        (the transformed priorities) at ``slot`` itself: each slot's latest measured fresh
        priority, the slots' stamps, the running maximum (``highest`` at slot ``top``)."""
        slots = slot.cpu().numpy()
        self._measured[slots] = values.cpu().numpy()
        self.timestamps.touch(slots)
        self.raise_max(highest, top)

    @property
    def stored_sum(self) -> float:
        return self.tree.total()

    @property
    def stored_min(self) -> float:
        return self.tree.minimum()

    def stored_priorities(self, index: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        return self._leaf_values(self.tree.leaves, index)

    def stored_minima(self, index: np.ndarray | torch.Tensor | None = None) -> np.ndarray:
        first = 1 << self.tree.depth
        return self._leaf_values(self.tree.mins[first : first + self._max_capacity], index)

    def _leaf_values(self, leaves: torch.Tensor, index: np.ndarray | torch.Tensor | None) -> np.ndarray:
        slots = np.arange(self.timestamps.size) if index is None else np.asarray(index).reshape(-1)
        return leaves[torch.from_numpy(slots)].double().numpy()

    # ----------------------------------------------------------------------------- state
    def _tree_state(self) -> dict[str, Any]:
        highest, slot = self._max_priority
        return {
            "_schema_version": self._STATE_SCHEMA_VERSION,
            "_alpha": self._alpha,
            "_beta": self._beta,
            "_eps": self._eps,
            "_max_priority": (None, None) if highest is None else (float(highest), int(slot)),
            "tree": self.tree.state_dict(),
        }

    def _load_tree_state(self, state: dict[str, Any]) -> None:
        self.tree.load_state_dict(state["tree"])
        self._alpha, self._beta, self._eps = state["_alpha"], state["_beta"], state["_eps"]
        highest, slot = state["_max_priority"]
        self._max_priority = (None, None)
        if highest is not None:
            self.raise_max(float(highest), int(slot))

    def state_dict(self) -> dict[str, Any]:
        """Plain data (numbers, tensors and arrays; loads with ``torch.load(weights_only=True)``)."""
        return {**self._tree_state(), "impper": self._impper_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Loads :meth:`state_dict`; another schema, capacity or sum-model setting is refused
        with nothing changed."""
        self._check_loadable(state_dict["impper"])
        self._load_tree_state(state_dict)
        self._load_impper_state(state_dict["impper"])

    def dumps(self, path: str | Path) -> None:
        path = Path(path).absolute()
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self._tree_state(), path / STATE_FILE)
        torch.save(self._impper_state(), path / IMPPER_FILE)

    def loads(self, path: str | Path) -> None:
        """Loads :meth:`dumps`'s files or an :class:`~torchrl_impper.ImpPERSampler`'s (TorchRL's
        trees' dump and the same Imp-PER file), so that a run checkpointed on the C++ trees
        continues on this tree."""
        path = Path(path).absolute()
        state = load_state(path / IMPPER_FILE)
        self._check_loadable(state)
        self._load_tree_state(tree_file_state(path, self._max_capacity))
        self._load_impper_state(state)
