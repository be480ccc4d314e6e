"""A prioritized draw, the learner's step and the priority write as one compiled graph.

::

    u ~ U[0, 1)^B                      (the sampler's generator, or torch's global RNG)
    ---------------------------------- one torch.compile graph ----------------------------------
    j, entries = sampler.graph_draw(tree, u, ...)   # inverse CDF on the tensor sum tree; PER:
                                       # priority_weight (P(j)/min P)^-beta; Imp-PER:
                                       # stored_probability p_j and the impper_state rows
    rows = column[j] for each stored entry the loss reads
    out, |delta| = FusedStep's step    # loss, autograd.grad, clip, Adam, a soft target update
    tree[j] <- (|delta_j| + eps)^alpha # only if every |delta_j| is finite and >= 0
    ---------------------------------------------------------------------------------------------
    sampler.record_write(...)          # the running max (PER's priority for new items); Imp-PER:
                                       # the measured fresh priorities and the slots' stamps

It runs what ``rb.sample()``, :class:`~.fused_step.FusedStep` and
``rb.update_tensordict_priority(batch)`` run, on the same numbers: the uniforms are drawn as the
sampler's ``sample`` draws them, so the slots, the entries, the step and the tree written are those
of the three calls (equal bit for bit eager, tested). The gain is the calls it removes: the
buffer's sample (its sampler call, the storage's gather into a TensorDict, the ``index`` and
sampler entries), the tree's own calls with their fixed costs, and the priority write's checks,
all paid once in the one graph.

What it needs, refused at construction otherwise: a sampler of :data:`TREE_SAMPLERS`
(:class:`~torchrl_impper.TensorPrioritizedSampler`, :class:`~torchrl_impper.TensorImpPERSampler`:
the tree the graph reads and writes), a 1-D tensor storage (TorchRL's ``LazyTensorStorage`` or
:class:`~torchrl_impper.GatherStorage`) on the tree's device, no transform on the buffer (the
graph reads the storage's tensors directly, so a transform would be skipped), and a
:class:`~.fused_step.FusedStep` over the loss. The loss's inputs come from the storage, except the
draw's entries.

A |delta| that is NaN, infinite or negative is refused after the graph with
:func:`~torchrl_impper.replay.checks.check_priority`'s error, the tree and the sampler as they were
(the write is a ``where`` on the check); the optimiser step of that batch has run, as in the
three-call path.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_impper._torchrl_compat import storage_data
from torchrl_impper.replay import checks
from torchrl_impper.replay.sum_tree import write_leaves
from torchrl_impper.replay.tensor_impper import TensorImpPERSampler
from torchrl_impper.replay.tensor_sampler import TensorPrioritizedSampler
from torchrl_impper.trainers.fused_step import FusedStep, own_code
from torchrl_impper.trainers.traced_values import TracedValues, compile_graph

# the samplers whose draw is tensor code on a tensor tree (graph_inputs, graph_draw, record_write)
TREE_SAMPLERS = (TensorPrioritizedSampler, TensorImpPERSampler)
TreeSampler = TensorPrioritizedSampler | TensorImpPERSampler


def refusal(replay: Any) -> str | None:
    """Why :class:`FusedReplayStep` cannot run on ``replay`` (``None``: it can)."""
    if not isinstance(replay, TensorDictReplayBuffer):
        return f"it draws from a TensorDictReplayBuffer, got {type(replay).__name__}"
    if not isinstance(replay.sampler, TREE_SAMPLERS):
        names = " or ".join(cls.__name__ for cls in TREE_SAMPLERS)
        return f"it draws from a {names}'s tree, the buffer has {type(replay.sampler).__name__}"
    storage = replay.storage
    if not isinstance(storage, TensorStorage) or storage.ndim != 1:
        return f"it gathers from a 1-D tensor storage, the buffer has {type(storage).__name__}"
    if replay.transform is not None and len(replay.transform):
        return "the buffer has a transform, which a draw from the storage's tensors would skip"
    return None


class FusedReplayStep:
    """``rb.sample()``, one :class:`~.fused_step.FusedStep` and the priority write, as one graph.

    Args:
        replay: the buffer (its sampler one of :data:`TREE_SAMPLERS`, its storage 1-D tensors,
            no transform).
        step: the learner's step; it compiles this graph as it compiles its own (its ``compiled``,
            ``mode`` and ``guards``), and its ``compile_clock`` counts this graph's compiles.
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
        self.sampler = cast(TreeSampler, replay.sampler)
        self.compile_clock = step.compile_clock
        self.last_index: torch.Tensor | None = None
        self.last_priority: torch.Tensor | None = None
        self._stored: tuple[Any, ...] | None = None  # the storage keys the loss reads, in the step's order
        self._columns: tuple[Any, tuple[torch.Tensor, ...]] | None = None  # (storage TensorDict, its tensors)
        graph = types.MethodType(own_code(FusedReplayStep.graph), self)
        compiled = compile_graph(graph, mode=step.mode, guards=step.guards) if step.compiled else graph
        self._fn: Callable[..., Any] = compiled
        self.traced = TracedValues(  # as FusedStep's
            self.traced_roots, skip=("report_diagnostics",), active=step.guards == "tensors"
        )

    def traced_roots(self) -> list[tuple[Any, ...]]:
        """What :meth:`graph` reads from Python besides the step's (:meth:`FusedStep.traced_roots`):
        the batch size, the sampler's ``alpha`` and ``eps`` and the tree's depth."""
        sampler = self.sampler
        return [
            *self.step.traced_roots(),
            ("FusedReplayStep", vars(self), ("batch_size", "sampler", "step")),
            ("sampler", vars(sampler), ("_alpha", "_eps", "tree")),
            ("sampler.tree", vars(sampler.tree), ("depth",)),
        ]

    @property
    def compiled(self) -> bool:
        return self.step.compiled

    @property
    def updates_target(self) -> bool:
        """Whether the step's graph runs the target update (:attr:`FusedStep.updates_target`)."""
        return self.step.updates_target

    @property
    def compiled_graph(self) -> Callable[..., Any]:
        """The graph as this step runs it (compiled, or the eager function), called on
        :meth:`graph_arguments` inside ``step.tracing()``."""
        return self._fn

    # ----------------------------------------------------------------------------- the graph
    def graph(
        self,
        uniform: torch.Tensor,
        inputs: tuple[torch.Tensor, ...],
        sums: torch.Tensor,
        mins: torch.Tensor,
        *columns: torch.Tensor,
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The traced function, on :meth:`graph_arguments`: the loss's outputs, the fresh
        |delta|, the slots, the values written (the tree's old ones where the check failed) and
        whether the check passed."""
        depth, sampler = self.sampler.tree.depth, self.sampler
        slot, entries = sampler.graph_draw(sums, mins, uniform, *inputs)
        rows = iter(column[slot] for column in columns)
        leaves = [entries[key] if key in entries else next(rows) for key in cast(tuple, self.step.entry_keys)]
        out, abs_td = self.step.learn(self.batch_size, *leaves)
        with torch.no_grad():
            priority = abs_td.reshape(-1).to(sums.dtype)
            valid = torch.isfinite(priority).all() & (priority >= 0).all()
            value = torch.where(valid, (priority + sampler.eps) ** sampler.alpha, sums[slot + (1 << depth)])
            write_leaves(sums, mins, slot, value, depth)
        return out, abs_td, slot, value, valid

    # ----------------------------------------------------------------------------- calls
    def _storage_columns(self) -> tuple[torch.Tensor, ...]:
        """The stored tensors the loss reads, cached while the storage keeps its TensorDict."""
        stored = storage_data(self.replay.storage)
        if self._columns is None or self._columns[0] is not stored:
            self._columns = (stored, tuple(stored.get(key) for key in cast(tuple, self._stored)))
        return self._columns[1]

    def _fix_entry(self, uniform: torch.Tensor, inputs: tuple[torch.Tensor, ...]) -> bool:
        """Keeps which of the step's entry leaves come from the storage; where the step has no
        entry yet, lets it fix one on the first draw's batch, drawn eagerly from the same numbers.
        Returns whether it fixed the step's entry."""
        tree = self.sampler.tree
        slot, entries = self.sampler.graph_draw(tree.sums, tree.mins, uniform, *inputs)
        fixed = self.step.entry_keys is None
        if fixed:
            batch = self.replay.storage.get(slot)
            batch.update(entries)
            self.step.fix_entry(batch)
        self._stored = tuple(key for key in cast(tuple, self.step.entry_keys) if key not in entries)
        return fixed

    def graph_arguments(self, uniform: torch.Tensor) -> tuple[Any, ...]:
        """The plain tensors at the graph's entry for a draw by ``uniform``: the uniforms, the
        sampler's :meth:`graph_inputs`, the tree's two arrays and the stored columns the loss
        reads (fixed by the first call)."""
        tree = self.sampler.tree
        return (uniform, self.sampler.graph_inputs(), tree.sums, tree.mins, *self._storage_columns())

    def __call__(self) -> TensorDictBase:
        checks.sampleable_size(self.replay.storage, type(self).__name__)
        self.traced.verify()  # before the uniforms: a refusal leaves the RNG as it was
        uniform = self.sampler.uniforms(self.batch_size)
        first = self._stored is None
        fixed = first and self._fix_entry(uniform, self.sampler.graph_inputs())
        try:
            with self.step.tracing():
                out, abs_td, slot, value, valid = self.compile_clock(self._fn, *self.graph_arguments(uniform))
        except BaseException:
            if first:  # a first batch the loss refused does not fix the entry of the next one
                self._stored = None
                if fixed:
                    self.step.reset_entry()
            raise
        self.traced.after_call()
        raw = abs_td.detach().reshape(-1)
        if not bool(valid):
            checks.check_priority(raw.cpu(), slot.numel())  # raises, naming the value
        top = int(raw.argmax())
        self.sampler.record_write(slot, value, float(raw[top]), int(slot[top]))
        self.last_index, self.last_priority = slot, abs_td
        return TensorDict(out, batch_size=[])
