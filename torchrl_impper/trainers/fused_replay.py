"""PER's draw, the learner's step and the priority write as one compiled graph.

::

    u ~ U[0, 1)^B                      (the sampler's generator, or torch's global RNG)
    ---------------------------------- one torch.compile graph ----------------------------------
    j, w = draw(tree, u, beta)         # inverse CDF on the tensor sum tree, w = (P(j)/min P)^-beta
    rows = column[j] for each stored entry the loss reads
    out, |delta| = FusedStep's step    # loss, autograd.grad, clip, Adam (fused_step.py)
    tree[j] <- (|delta_j| + eps)^alpha # only if every |delta_j| is finite and >= 0
    ---------------------------------------------------------------------------------------------
    the running max of |delta| (PER's priority for new items) raised, or the step refused

It runs what ``rb.sample()``, :class:`~.fused_step.FusedStep` and
``rb.update_tensordict_priority(batch)`` run, on the same numbers: the uniforms are drawn as
:meth:`~torchrl_impper.TensorPrioritizedSampler.sample` draws them, so the slots, the weights,
the step and the tree written are those of the three calls (equal bit for bit eager, tested). The
gain is the calls it removes: the buffer's sample (its sampler call, the storage's gather into a
TensorDict, the ``index`` and weight entries), the tree's two compiled calls with their fixed
costs, and the priority write's checks, all paid once in the one graph.

What it needs, refused at construction otherwise: a :class:`~torchrl_impper.TensorPrioritizedSampler`
(the tree the graph reads and writes), a 1-D tensor storage (TorchRL's ``LazyTensorStorage`` or
:class:`~torchrl_impper.GatherStorage`) on the tree's device, no transform on the buffer (the
graph reads the storage's tensors directly, so a transform would be skipped), and a
:class:`~.fused_step.FusedStep` over the loss. The loss's inputs come from the storage, except the
draw's ``priority_weight``.

A |delta| that is NaN, infinite or negative is refused after the graph with
:func:`~torchrl_impper.replay.checks.check_priority`'s error, the tree as it was (the write is a
``where`` on the check); the optimiser step of that batch has run, as in the three-call path.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_impper._torchrl_compat import set_trace_autograd_ops, storage_data
from torchrl_impper.replay import checks
from torchrl_impper.replay.sum_tree import write_leaves
from torchrl_impper.replay.tensor_sampler import TensorPrioritizedSampler, draw
from torchrl_impper.trainers.fused_step import FusedStep, own_code

WEIGHT_KEY = "priority_weight"  # the draw's entry, as TensorPrioritizedSampler.sample names it


def refusal(replay: Any) -> str | None:
    """Why :class:`FusedReplayStep` cannot run on ``replay`` (``None``: it can)."""
    if not isinstance(replay, TensorDictReplayBuffer):
        return f"it draws from a TensorDictReplayBuffer, got {type(replay).__name__}"
    if not isinstance(replay.sampler, TensorPrioritizedSampler):
        return (
            f"it draws from a TensorPrioritizedSampler's tree, the buffer has {type(replay.sampler).__name__}"
        )
    storage = replay.storage
    if not isinstance(storage, TensorStorage) or storage.ndim != 1:
        return f"it gathers from a 1-D tensor storage, the buffer has {type(storage).__name__}"
    if replay.transform is not None and len(replay.transform):
        return "the buffer has a transform, which a draw from the storage's tensors would skip"
    return None


class FusedReplayStep:
    """``rb.sample()``, one :class:`~.fused_step.FusedStep` and the priority write, as one graph.

    Args:
        replay: the buffer (its sampler a :class:`~torchrl_impper.TensorPrioritizedSampler`, its
            storage 1-D tensors, no transform).
        step: the learner's step; it compiles this graph as it compiles its own (its ``compiled``
            and ``mode``), and its ``compile_clock`` counts this graph's compiles.
        batch_size: items per draw (default: the buffer's ``batch_size``).

    Calling it draws, learns and writes, and returns the loss's output TensorDict (detached);
    :attr:`last_index` and :attr:`last_priority` hold the slots drawn and their fresh
    :math:`|\\delta|`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl_impper import ImpPERLoss, TensorPrioritizedSampler
        >>> spec = OneHot(2)
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["obs"], spec=spec)
        >>> loss = ImpPERLoss(DQNLoss(actor, action_space=spec, delay_value=True), correction="per")
        >>> opt = torch.optim.Adam(loss.loss_module.value_network_params.values(True, True), lr=1e-3)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100),
        ...     sampler=TensorPrioritizedSampler(100, 0.6, 0.4), batch_size=8)
        >>> _ = rb.extend(TensorDict(obs=torch.randn(20, 3), action=torch.eye(2)[torch.arange(20) % 2],
        ...     next=TensorDict(obs=torch.randn(20, 3), reward=torch.ones(20, 1),
        ...     done=torch.zeros(20, 1, dtype=torch.bool), terminated=torch.zeros(20, 1, dtype=torch.bool),
        ...     batch_size=[20]), batch_size=[20]))
        >>> step = FusedReplayStep(rb, FusedStep(loss, opt, ("loss",), grad_clip=10.0, compile=False))
        >>> out = step()
        >>> written = rb.sampler.tree.leaves[step.last_index]  # (|delta| + eps)^alpha, as written
        >>> raw = step.last_priority.reshape(-1).double()
        >>> step.last_index.shape, torch.equal(written, (raw + 1e-8) ** 0.6)
        (torch.Size([8]), True)
    """

    def __init__(
        self, replay: TensorDictReplayBuffer, step: FusedStep, *, batch_size: int | None = None
    ) -> None:
        reason = refusal(replay)
        if reason is not None:
            raise TypeError(f"FusedReplayStep cannot run here: {reason}. Use rb.sample() and the FusedStep.")
        size = replay.batch_size if batch_size is None else batch_size
        self.batch_size = checks.check_positive_int("batch_size", size)
        self.replay, self.step = replay, step
        self.sampler = cast(TensorPrioritizedSampler, replay.sampler)
        self.compile_clock = step.compile_clock
        self.last_index: torch.Tensor | None = None
        self.last_priority: torch.Tensor | None = None
        self._stored: tuple[Any, ...] = ()  # the storage keys the loss reads, in the step's order
        self._columns: tuple[Any, tuple[torch.Tensor, ...]] | None = None  # (storage TensorDict, its tensors)
        graph = types.MethodType(own_code(FusedReplayStep._graph), self)
        compiled = torch.compile(graph, fullgraph=True, mode=step.mode) if step.compiled else graph
        self._fn: Callable[..., Any] = compiled

    @property
    def compiled(self) -> bool:
        return self.step.compiled

    # ----------------------------------------------------------------------------- the graph
    def _graph(
        self,
        uniform: torch.Tensor,
        beta: torch.Tensor,
        sums: torch.Tensor,
        mins: torch.Tensor,
        *columns: torch.Tensor,
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The traced function: the loss's outputs, the fresh |delta|, the slots, whether the
        |delta| were written, their max and its position in the batch."""
        depth, sampler = self.sampler.tree.depth, self.sampler
        slot, weight = draw(sums, mins, uniform, beta, depth)
        rows = iter(column[slot] for column in columns)
        leaves = [weight if key == WEIGHT_KEY else next(rows) for key in cast(tuple, self.step.entry_keys)]
        out, abs_td = self.step.learn(self.batch_size, *leaves)
        with torch.no_grad():
            priority = abs_td.reshape(-1).to(sums.dtype)
            valid = torch.isfinite(priority).all() & (priority >= 0).all()
            value = torch.where(valid, (priority + sampler.eps) ** sampler.alpha, sums[slot + (1 << depth)])
            write_leaves(sums, mins, slot, value, depth)
        return out, abs_td, slot, valid, priority.max(), priority.argmax()

    # ----------------------------------------------------------------------------- calls
    def _storage_columns(self) -> tuple[torch.Tensor, ...]:
        """The stored tensors the loss reads, cached while the storage keeps its TensorDict."""
        stored = storage_data(self.replay.storage)
        if self._columns is None or self._columns[0] is not stored:
            self._columns = (stored, tuple(stored.get(key) for key in self._stored))
        return self._columns[1]

    def _fix_entry(self, uniform: torch.Tensor) -> None:
        """Lets the step fix its entry on the first draw's batch, drawn eagerly from the same
        numbers, and keeps which of the entry's leaves come from the storage."""
        tree = self.sampler.tree
        slot, weight = draw(tree.sums, tree.mins, uniform, self.sampler.beta_tensor, tree.depth)
        batch = self.replay.storage.get(slot)
        batch.set(WEIGHT_KEY, weight)
        self.step.fix_entry(batch)
        self._stored = tuple(key for key in cast(tuple, self.step.entry_keys) if key != WEIGHT_KEY)

    def __call__(self) -> TensorDictBase:
        sampler = self.sampler
        checks.sampleable_size(self.replay.storage, type(self).__name__)
        tree, uniform = sampler.tree, sampler.uniforms(self.batch_size)
        first = self.step.entry_keys is None
        if first:
            self._fix_entry(uniform)
        before = set_trace_autograd_ops(True)
        try:
            out, abs_td, slot, valid, highest, top = self.compile_clock(
                self._fn, uniform, sampler.beta_tensor, tree.sums, tree.mins, *self._storage_columns()
            )
        except BaseException:
            if first:
                self.step.reset_entry()
            raise
        finally:
            set_trace_autograd_ops(before)
        if not bool(valid):
            checks.check_priority(abs_td.detach().cpu(), slot.numel())  # raises, naming the value
        sampler.raise_max(float(highest), int(slot[int(top)]))
        self.last_index, self.last_priority = slot, abs_td
        return TensorDict(out, batch_size=[])
