"""Proportional PER on a sum tree held in torch tensors (:mod:`~torchrl_impper.replay.sum_tree`).

:class:`TensorPrioritizedSampler` is TorchRL's :class:`~torchrl.data.PrioritizedSampler` (a
subclass: TorchRL's buffers treat it as one) with its two C++ segment trees replaced by one
:class:`~torchrl_impper.replay.sum_tree.TensorSumTree` on the memory's device. It draws TorchRL's
law, item ``j`` with

.. math::  P(j) = \\frac{(|\\delta_j| + \\epsilon)^\\alpha}{\\sum_i (|\\delta_i| + \\epsilon)^\\alpha},
           \\qquad w_j = \\left(\\frac{P(j)}{\\min_i P(i)}\\right)^{-\\beta}
           \\ (\\texttt{priority\\_weight}),

and a draw and a priority write are one kernel each (:func:`draw`, :func:`write_priorities`), plain
tensors in and out, which run eager or through ``torch.compile`` (``compile=True``) and which a
larger compiled step can call inline.

When to use which (docs/benchmarks.md measures both): eager, a draw is 13 small ops per level of
the descent; compiled, each call pays ``torch.compile``'s fixed cost (dynamo's guards and the
wrappers around the kernel). On a CPU, through this sampler's two calls, TorchRL's C++ trees
(:class:`~torchrl_impper.CheckedPrioritizedSampler`, what ``replay=per`` uses) are faster either
way; the tensor tree is for a memory on CUDA, where it stays on the device, and for a step compiled
as a whole, which calls the kernels inline and pays the fixed cost once.

Differences from TorchRL's sampler, all deliberate: the uniform numbers come from the buffer's
``torch.Generator`` or else from torch's global RNG (TorchRL's CPU path uses NumPy's), so a run is
reproduced by ``torch.manual_seed``; a draw never lands on an unwritten slot (the descent avoids
empty subtrees), so TorchRL's step-left repair is not needed; the running maximum priority is
kept since instantiation (``max_priority_within_buffer`` is not offered); bad input is refused as
:class:`~torchrl_impper.CheckedPrioritizedSampler` refuses it, with nothing changed.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import torch
from tensordict import MemoryMappedTensor
from torchrl.data import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay import checks
from torchrl_impper.replay.sum_tree import TensorSumTree, compiled, find_leaves, write_leaves

STATE_FILE = "tensor_sampler.pt"  # dumps/loads: the sampler's state in a directory
TORCHRL_METADATA = "sampler_metadata.json"  # what TorchRL's PrioritizedSampler.dumps writes beside its trees


def draw(
    sums: torch.Tensor, mins: torch.Tensor, uniform: torch.Tensor, beta: torch.Tensor, depth: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slots drawn with probability :math:`P(j)` from uniforms in :math:`[0, 1)`, and their
    weights :math:`(P(j) / \\min_i P(i))^{-\\beta}` in the default float type (float32, as
    TorchRL's default sampler gives them: a float64 weight would promote the loss).

    >>> sums = torch.tensor([0.0, 4.0, 1.0, 3.0, 1.0, 0.0, 2.0, 1.0], dtype=torch.float64)
    >>> mins = torch.tensor([0.0, 1.0, 1.0, 1.0, 1.0, torch.inf, 2.0, 1.0], dtype=torch.float64)
    >>> slot, weight = draw(sums, mins, torch.tensor([0.1, 0.5], dtype=torch.float64), torch.tensor(1.0), 2)
    >>> slot.tolist(), weight.tolist()
    ([0, 2], [1.0, 0.5])
    """
    slot = find_leaves(sums, uniform * sums[1], depth)
    weight = (sums[slot + (1 << depth)] / mins[1]) ** -beta
    return slot, weight.to(torch.get_default_dtype())


def write_priorities(
    sums: torch.Tensor,
    mins: torch.Tensor,
    slot: torch.Tensor,
    priority: torch.Tensor,
    eps: float,
    alpha: float,
    depth: int,
) -> None:
    """Stores :math:`(|\\delta_j| + \\epsilon)^\\alpha` at each slot (``priority``: one per slot)."""
    write_leaves(sums, mins, slot, (priority.to(sums.dtype) + eps) ** alpha, depth)


def write_then_draw(
    sums: torch.Tensor,
    mins: torch.Tensor,
    slot: torch.Tensor,
    priority: torch.Tensor,
    uniform: torch.Tensor,
    beta: torch.Tensor,
    eps: float,
    alpha: float,
    depth: int,
    columns: tuple[torch.Tensor, ...],
) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, ...]]:
    """One training step's replay traffic as one kernel: the last batch's priorities written
    (:func:`write_priorities`), the next batch drawn (:func:`draw`) and its rows gathered from
    the memory's ``columns`` (each indexed by slot on its first dimension). Returns the slots,
    their weights and the gathered rows. Compiled, its fixed cost is paid once a step instead of
    three times.

    >>> f64 = torch.float64
    >>> sums, mins = torch.zeros(8, dtype=f64), torch.full((8,), torch.inf, dtype=f64)
    >>> write_priorities(sums, mins, torch.arange(4), torch.ones(4, dtype=f64), 1e-8, 1.0, 2)
    >>> obs = torch.arange(4.0) * 10
    >>> slot, weight, (rows,) = write_then_draw(
    ...     sums, mins, torch.tensor([2]), torch.tensor([97.0], dtype=f64),
    ...     torch.tensor([0.5, 0.99], dtype=f64), torch.tensor(0.0), 1e-8, 1.0, 2, (obs,))
    >>> slot.tolist(), rows.tolist()  # slot 2 now holds 97 of the 100 units of mass
    ([2, 3], [20.0, 30.0])
    """
    write_priorities(sums, mins, slot, priority, eps, alpha, depth)
    drawn, weight = draw(sums, mins, uniform, beta, depth)
    return drawn, weight, tuple(column[drawn] for column in columns)


class OnTensorTree:
    """What the samplers whose trees are one :class:`~torchrl_impper.replay.sum_tree.TensorSumTree`
    (``self.tree``) share, ahead of TorchRL's bases in their MRO: where the tree lives, the uniforms
    a draw descends it by, and the re-transform when ``alpha`` changes."""

    tree: TensorSumTree
    dtype: torch.dtype
    _rng: torch.Generator | None
    _eps: float

    @property
    def device(self) -> torch.device:
        return self.tree.sums.device

    def uniforms(self, batch_size: int) -> torch.Tensor:
        """The numbers in :math:`[0, 1)` a draw of ``batch_size`` slots descends the tree by: from
        the buffer's generator, else torch's global RNG."""
        return torch.rand(batch_size, generator=self._rng, dtype=self.dtype, device=self.device)

    def _retransform_priority_trees(self, old_alpha: float, new_alpha: float) -> None:
        retransform(self.tree, old_alpha, new_alpha, self._eps)


class TensorPrioritizedSampler(OnTensorTree, PrioritizedSampler):
    """TorchRL's proportional PER sampler on a tensor sum tree.

    Args:
        max_capacity: memory size :math:`N`.
        alpha: priority exponent :math:`\\alpha \\ge 0`.
        beta: importance exponent :math:`\\beta \\in [0, 1]` (anneal it with TorchRL's
            :class:`~torchrl.data.replay_buffers.LinearScheduler` on ``"beta"``).
        eps: priority offset :math:`\\epsilon > 0` (TorchRL's default).

    Keyword Args:
        dtype: the tree's float type (float64 by default).
        device: the tree's device; ``None`` puts it on the memory's device at the first write.
        compile: run the draw and the write through ``torch.compile``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), sampler=TensorPrioritizedSampler(100, 1.0, 0.4), batch_size=4)
        >>> _ = rb.extend(TensorDict(obs=torch.arange(10.0), batch_size=[10]))
        >>> rb.update_priority(torch.arange(10), torch.tensor([1.0] + [0.0] * 9))
        >>> rb.sample()["index"].tolist()  # slot 0 holds almost all the mass
        [0, 0, 0, 0]
    """

    _device: torch.device | None  # set by TorchRL's __init__: the device asked for, if any
    _highest: tuple[float, int] | None  # the raw running maximum priority and its slot

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        compile: bool = False,
    ) -> None:
        checks.check_positive_int("max_capacity", max_capacity)
        checks.check_alpha(alpha)
        checks.check_beta(beta)
        checks.check_eps(eps)
        self.compiled = compile
        self._draw = compiled(draw) if compile else draw
        self._write = compiled(write_priorities) if compile else write_priorities
        super().__init__(max_capacity, alpha, beta, eps, dtype=dtype, device=device)

    def _init(self) -> None:
        """A new, empty tree (TorchRL's ``_init`` builds its C++ trees here)."""
        self.tree = TensorSumTree(self._max_capacity, dtype=self.dtype, device=self._device)
        self._beta_tensor = torch.tensor(self._beta, dtype=self.dtype, device=self.tree.sums.device)
        self._highest = None

    @property
    def beta(self) -> float:
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        """A new ``beta`` (checked), copied into the 0-d tensor the draw reads."""
        self._beta = checks.check_beta(float(value))
        self._beta_tensor.fill_(self._beta)

    @property
    def alpha(self) -> float:
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        """Re-transforms the stored values to the new exponent, as TorchRL does."""
        PrioritizedSampler.alpha.fset(self, checks.check_alpha(value))

    @property
    def eps(self) -> float:
        """:math:`\\epsilon`, the priority offset."""
        return self._eps

    def _place(self, storage: Storage | None) -> None:
        """With ``device=None``, moves the still-empty tree to the memory's device."""
        if self._device is not None or storage is None or self._highest is not None:
            return
        device = getattr(storage, "device", None)
        if device not in (None, "auto") and torch.device(device) != self.device:
            self._device = torch.device(device)
            self._init()

    # ----------------------------------------------------------------------------- draws
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``batch_size`` slots drawn with probability :math:`P(j)`, and ``priority_weight``."""
        checks.sampleable_size(storage, type(self).__name__)
        tree = self.tree
        slot, weight = self._draw(
            tree.sums, tree.mins, self.uniforms(batch_size), self.beta_tensor, tree.depth
        )
        return slot, {"priority_weight": weight}

    def graph_inputs(self) -> tuple[torch.Tensor, ...]:
        """The tensors :meth:`graph_draw` reads besides the tree: ``beta`` as a 0-d tensor."""
        return (self._beta_tensor,)

    def graph_draw(
        self, sums: torch.Tensor, mins: torch.Tensor, uniform: torch.Tensor, beta: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """:meth:`sample`'s draw and entries as tensor code (for a compiled step to inline)."""
        slot, weight = draw(sums, mins, uniform, beta, self.tree.depth)
        return slot, {"priority_weight": weight}

    def record_write(self, slot: torch.Tensor, values: torch.Tensor, highest: float, top: int) -> None:
        """What :meth:`update_priority` does besides the tree, for a step that wrote ``values`` at
        ``slot`` itself: the running maximum raised to ``highest`` (at slot ``top``)."""
        self.raise_max(highest, top)

    @property
    def beta_tensor(self) -> torch.Tensor:
        """``beta`` as the 0-d tensor the draw reads (filled in place when ``beta`` changes)."""
        return self._beta_tensor

    # ----------------------------------------------------------------------------- writes
    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Stores :math:`(|\\delta_j| + \\epsilon)^\\alpha` at slots ``index`` and raises the running
        maximum; refuses (nothing written) an index outside ``0..len(storage)-1``, a non-integer or
        N-d index, a priority that is NaN, inf or negative, or neither one number nor one per index."""
        self._place(storage)
        index = torch.as_tensor(index, device=self.device)
        priority = torch.as_tensor(priority).detach()
        size = self._max_capacity if storage is None else len(storage)
        checks.check_slots(index, size, type(self).__name__)
        index = index.reshape(-1)
        highest = checks.check_priority(priority.cpu(), index.numel())
        if index.numel() == 0:
            return
        priority = priority.to(self.device, self.dtype).reshape(-1).expand(index.numel())
        self._write(self.tree.sums, self.tree.mins, index, priority, self._eps, self._alpha, self.tree.depth)
        self.raise_max(highest, int(index[int(priority.argmax())]))

    def raise_max(self, highest: float, slot: int) -> None:
        """Raises the running maximum priority to the raw ``highest``, written at ``slot``, if it is
        larger (a step that writes the tree itself, :class:`~torchrl_impper.FusedReplayStep`, calls it)."""
        if self._highest is None or highest > self._highest[0]:
            self._highest = (highest, slot)

    @property
    def default_priority(self) -> float:
        """The raw running maximum priority (1 before any write): what a new item gets."""
        return 1.0 if self._highest is None else self._highest[0]

    def _empty(self) -> None:
        self._init()

    # ----------------------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Plain data (numbers and tensors; loads with ``torch.load(weights_only=True)``)."""
        return {
            "_schema_version": self._STATE_SCHEMA_VERSION,
            "_alpha": self._alpha,
            "_beta": self._beta,
            "_eps": self._eps,
            "_max_priority": (None, None) if self._highest is None else self._highest,
            "tree": self.tree.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Loads :meth:`state_dict`; a state of another capacity is refused with nothing changed."""
        self.tree.load_state_dict(state_dict["tree"])
        self._alpha, self._eps = state_dict["_alpha"], state_dict["_eps"]
        self.beta = state_dict["_beta"]
        highest, slot = state_dict["_max_priority"]
        self._highest = None if highest is None else (float(highest), int(slot))

    def dumps(self, path: str | Path) -> None:
        path = Path(path).absolute()
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / STATE_FILE)

    def loads(self, path: str | Path) -> None:
        """Loads :meth:`dumps`'s file or, where there is none, the files TorchRL's
        :class:`~torchrl.data.PrioritizedSampler` dumps (:func:`torchrl_dump_state`), so that a
        memory checkpointed on the C++ trees continues on this tree."""
        self.load_state_dict(tree_file_state(path, self._max_capacity))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, eps={self._eps}, "
            f"compile={self.compiled})"
        )


def retransform(tree: TensorSumTree, old_alpha: float, new_alpha: float, eps: float) -> None:
    """The written leaves :math:`(|\\delta| + \\epsilon)^{\\alpha_{old}}` re-expressed with
    :math:`\\alpha_{new}` (TorchRL's rule when ``alpha`` changes); with :math:`\\alpha_{old} = 0`
    the raw priorities are lost (every leaf is 1), so the tree stays and a warning says so."""
    leaves = tree.leaves
    written = leaves > 0
    if not bool(written.any()):
        return
    if old_alpha == 0:
        warnings.warn(
            "alpha changed away from 0: the raw priorities cannot be recovered from the tree "
            "(alpha = 0 stores 1 for every item), so sampling stays uniform until each item's "
            "priority is next written.",
            stacklevel=4,
        )
        return
    raw = (leaves[written].double() ** (1.0 / old_alpha) - eps).clamp_min(0)
    values = ((raw + eps) ** new_alpha).to(leaves.dtype)
    minima = torch.full_like(leaves, torch.inf)
    new_leaves = torch.zeros_like(leaves)
    new_leaves[written], minima[written] = values, values
    tree.load_state_dict({"leaves": new_leaves, "minima": minima})


def torchrl_dump_state(path: Path, capacity: int) -> dict[str, Any]:
    """The state (:meth:`TensorPrioritizedSampler.state_dict`'s layout) of what TorchRL's
    :class:`~torchrl.data.PrioritizedSampler` dumps into ``path``: its two trees' leaves (float64
    memmaps) and its metadata; a dump of another capacity is refused."""
    metadata = json.loads((path / TORCHRL_METADATA).read_text())
    if metadata["_max_capacity"] != capacity:
        raise ValueError(
            f"the saved sampler holds {metadata['_max_capacity']} slots, this one {capacity}: "
            "build the sampler with the checkpoint's capacity."
        )
    leaves = {
        name: MemoryMappedTensor.from_filename(
            filename=path / f"{tree}.memmap", dtype=torch.float64, shape=(capacity,)
        ).clone()
        for name, tree in (("leaves", "sumtree"), ("minima", "mintree"))
    }
    written = leaves["leaves"] > 0  # TorchRL's min tree holds its neutral value where unwritten
    leaves["minima"] = torch.where(written, leaves["minima"], torch.inf)
    highest, slot = metadata["_max_priority"]
    return {
        "_alpha": metadata["_alpha"],
        "_beta": metadata["_beta"],
        "_eps": metadata["_eps"],
        "_max_priority": (highest, None if slot is None else int(slot)),
        "tree": leaves,
    }


def tree_file_state(path: str | Path, capacity: int) -> dict[str, Any]:
    """The tree state in ``path``: this module's file (:data:`STATE_FILE`, read with
    ``weights_only=True``) or, where there is none, TorchRL's dump (:func:`torchrl_dump_state`)."""
    path = Path(path).absolute()
    if (path / STATE_FILE).exists() or not (path / TORCHRL_METADATA).exists():
        return torch.load(path / STATE_FILE, weights_only=True)
    return torchrl_dump_state(path, capacity)
