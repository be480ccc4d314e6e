"""A sum tree and a min tree held in torch tensors, with plain-tensor kernels ``torch.compile`` fuses.

The trees are two flat tensors of ``2 P`` nodes, :math:`P = 2^d \\ge N` (``d``, the depth, is
:func:`tree_depth`): node ``1`` is the root, node ``k`` has the children ``2k`` and ``2k + 1``,
and leaf ``i`` (slot ``i`` of the memory) is node ``P + i``. Every inner node holds

.. math::  s_k = s_{2k} + s_{2k+1}, \\qquad m_k = \\min(m_{2k}, m_{2k+1}),

recomputed from its children on every write (no running deltas, so no drift: the root is the sum of
the leaves as float addition in tree order gives it). An unwritten leaf holds ``s = 0`` and
``m = inf``.

The two kernels take tensors and a Python ``int`` (the depth) and nothing else, so the same code runs
eager, alone under ``torch.compile`` (:func:`compiled`), or inlined into a larger compiled step:

* :func:`find_leaves` -- the inverse CDF: for each mass :math:`u \\in [0, s_1)`, the leaf ``i`` with
  :math:`\\sum_{j<i} s_j < u \\le \\sum_{j \\le i} s_j`, by a descent of ``d`` levels (a gather and a
  ``where`` each). It never enters a subtree whose sum is 0, so it returns a written leaf even where
  float rounding puts ``u`` past the last one.
* :func:`write_leaves` -- sets ``B`` leaves and recomputes their ``d`` ancestors, level by level
  (a gather and a scatter each). Where a leaf appears twice in one write, the later value wins,
  as with sequential writes.

:func:`write_leaf` is the one-leaf write on a CPU tree in NumPy scalar steps, the same float
additions and minima node by node: a collector's one-frame batch writes one new leaf a frame, and
there a compiled call's fixed cost is most of the write.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

Kernel = Callable[..., Any]


def tree_depth(capacity: int) -> int:
    """:math:`d = \\lceil \\log_2 N \\rceil`, the levels below the root (``0`` for one slot)."""
    return max(0, math.ceil(math.log2(capacity)))


def find_leaves(sums: torch.Tensor, mass: torch.Tensor, depth: int) -> torch.Tensor:
    """The leaf (slot) each ``mass`` falls in: the descent of the module docstring.

    At a node with children sums ``(l, r)`` the descent goes right when ``r > 0`` and either
    ``u > l`` or ``l = 0`` (taking ``u - l`` along), else left.

    >>> sums = torch.tensor([0.0, 4.0, 1.0, 3.0, 1.0, 0.0, 2.0, 1.0], dtype=torch.float64)
    >>> find_leaves(sums, torch.tensor([0.5, 1.0, 1.5, 3.0, 3.9], dtype=torch.float64), 2).tolist()
    [0, 0, 2, 2, 3]
    """
    node = torch.ones_like(mass, dtype=torch.long)
    for _ in range(depth):
        left = 2 * node
        left_sum, right_sum = sums[left], sums[left + 1]
        right = (right_sum > 0) & ((mass > left_sum) | (left_sum <= 0))
        mass = torch.where(right, mass - left_sum, mass)
        node = torch.where(right, left + 1, left)
    return node - (1 << depth)


def write_leaves(
    sums: torch.Tensor, mins: torch.Tensor, leaf: torch.Tensor, value: torch.Tensor, depth: int
) -> None:
    """``sums[P + i] = mins[P + i] = value`` for each leaf ``i`` of ``leaf``, then every ancestor
    recomputed from its two children (in place; the later of two writes to one leaf wins).

    >>> f64 = torch.float64
    >>> sums, mins = torch.zeros(8, dtype=f64), torch.full((8,), torch.inf, dtype=f64)
    >>> write_leaves(sums, mins, torch.tensor([0, 3, 0]), torch.tensor([5.0, 2.0, 1.0], dtype=f64), 2)
    >>> sums.tolist()[1:], mins.tolist()[1:]
    ([3.0, 1.0, 2.0, 1.0, 0.0, 0.0, 2.0], [1.0, 1.0, 2.0, 1.0, inf, inf, 2.0])
    """
    # every occurrence of a leaf takes the value of its last one (a stable sort keeps the
    # occurrences in order), so a scatter of duplicates is the same whichever write lands
    leaf, order = torch.sort(leaf, stable=True)
    count = leaf.numel()
    position = torch.arange(count, device=leaf.device)
    group_end = torch.ones_like(leaf, dtype=torch.bool)
    group_end[:-1] = leaf[1:] != leaf[:-1]
    last = torch.where(group_end, position, count).flip(0).cummin(0).values.flip(0)
    value = value[order[last]]
    node = leaf + (1 << depth)
    sums.index_put_((node,), value)
    mins.index_put_((node,), value)
    for _ in range(depth):
        node = node >> 1
        left = 2 * node
        sums.index_put_((node,), sums[left] + sums[left + 1])
        mins.index_put_((node,), torch.minimum(mins[left], mins[left + 1]))


def write_leaf(sums: torch.Tensor, mins: torch.Tensor, leaf: int, value: float, depth: int) -> None:
    """:func:`write_leaves` for one ``leaf`` of a CPU tree, through NumPy views of the two tensors:
    ``sums[P + i] = mins[P + i] = value``, then each ancestor from its two children, the same
    arithmetic in the same order (so the same values, bit for bit).

    >>> f64 = torch.float64
    >>> sums, mins = torch.zeros(8, dtype=f64), torch.full((8,), torch.inf, dtype=f64)
    >>> write_leaf(sums, mins, 3, 2.0, 2)
    >>> write_leaf(sums, mins, 0, 1.0, 2)
    >>> sums.tolist()[1:], mins.tolist()[1:]
    ([3.0, 1.0, 2.0, 1.0, 0.0, 0.0, 2.0], [1.0, 1.0, 2.0, 1.0, inf, inf, 2.0])
    """
    s, m = sums.numpy(), mins.numpy()
    node = leaf + (1 << depth)
    s[node] = m[node] = value
    for _ in range(depth):
        node >>= 1
        s[node] = s[2 * node] + s[2 * node + 1]
        m[node] = np.minimum(m[2 * node], m[2 * node + 1])


def build_levels(sums: torch.Tensor, mins: torch.Tensor, depth: int) -> None:
    """Recomputes every inner node from the leaves, bottom up, in ``d`` vectorised passes."""
    for level in range(depth - 1, -1, -1):
        low, high = 1 << level, 2 << level
        sums[low:high] = sums[2 * low : 2 * high : 2] + sums[2 * low + 1 : 2 * high : 2]
        mins[low:high] = torch.minimum(mins[2 * low : 2 * high : 2], mins[2 * low + 1 : 2 * high : 2])


_COMPILED: dict[Kernel, Kernel] = {}


def compiled(kernel: Kernel) -> Kernel:
    """``kernel`` through ``torch.compile``, one compiled function per kernel for the process.
    Dynamo specialises it per depth; a second batch size (a write of a collector's batch beside
    one of a sampled batch) compiles it once more with the size dynamic. A kernel's float
    hyper-parameters that change while training (PER's annealed ``beta``) are 0-d tensors, so that
    a new value is not a new specialisation."""
    if kernel not in _COMPILED:
        _COMPILED[kernel] = torch.compile(kernel, fullgraph=True)
    return _COMPILED[kernel]


class TensorSumTree:
    """The two trees of ``capacity`` slots as tensors on ``device``, and the kernels that use them.

    Args:
        capacity: :math:`N`, the number of leaves.
        dtype: the trees' float type (float64 by default: at :math:`N = 10^6` float32 sums lose the
            smallest priorities' mass).
        device: where the trees live (the memory's device).

    Examples:
        >>> tree = TensorSumTree(5)
        >>> tree.write(torch.tensor([0, 2, 4]), torch.tensor([1.0, 2.0, 1.0], dtype=torch.float64))
        >>> tree.total(), tree.minimum()
        (4.0, 1.0)
        >>> tree.find(torch.tensor([0.5, 1.5, 3.5], dtype=torch.float64)).tolist()
        [0, 2, 4]
    """

    def __init__(
        self,
        capacity: int,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> None:
        if not dtype.is_floating_point:
            raise ValueError(f"the trees need a float dtype, got dtype={dtype}.")
        self.capacity = capacity
        self.depth = tree_depth(capacity)
        nodes = 2 << self.depth
        self.sums = torch.zeros(nodes, dtype=dtype, device=device)
        self.mins = torch.full((nodes,), math.inf, dtype=dtype, device=device)

    @property
    def leaves(self) -> torch.Tensor:
        """The ``capacity`` leaf values (a view)."""
        first = 1 << self.depth
        return self.sums[first : first + self.capacity]

    def total(self) -> float:
        """:math:`s_1`, the sum of every leaf."""
        return float(self.sums[1])

    def minimum(self) -> float:
        """:math:`m_1`, the smallest written leaf (``inf`` before any write)."""
        return float(self.mins[1])

    def find(self, mass: torch.Tensor) -> torch.Tensor:
        """:func:`find_leaves` on this tree (eager)."""
        return find_leaves(self.sums, mass.to(self.sums.dtype), self.depth)

    def write(self, leaf: torch.Tensor, value: torch.Tensor) -> None:
        """:func:`write_leaves` on this tree (eager; ``value``: one per leaf)."""
        write_leaves(self.sums, self.mins, leaf, value.to(self.sums.dtype), self.depth)

    def reset(self) -> None:
        """Every leaf unwritten again."""
        self.sums.zero_()
        self.mins.fill_(math.inf)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The leaves' sum and min values (the inner nodes follow from them)."""
        first = 1 << self.depth
        return {
            "leaves": self.leaves.clone(),
            "minima": self.mins[first : first + self.capacity].clone(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Loads :meth:`state_dict`'s leaves and rebuilds the inner nodes; a state of another
        capacity is refused with nothing changed."""
        leaves, minima = state["leaves"], state["minima"]
        if leaves.shape != (self.capacity,) or minima.shape != (self.capacity,):
            raise ValueError(
                f"the saved tree holds {tuple(leaves.shape)} leaves, this one {self.capacity}: "
                "build the sampler with the checkpoint's capacity."
            )
        first = 1 << self.depth
        self.reset()
        self.sums[first : first + self.capacity] = leaves.to(self.sums)
        self.mins[first : first + self.capacity] = minima.to(self.mins)
        build_levels(self.sums, self.mins, self.depth)
