"""The learner's whole gradient step as one compiled graph with plain tensors at its entry.

::

    batch leaves (plain tensors) -> TensorDict -> loss (ImpPERLoss over TorchRL's loss)
        -> torch.autograd.grad -> clip to the total norm -> Adam on the optimiser's own state
        -> the loss's outputs and the fresh |td|

:class:`~torchrl_impper.trainers.update.GradientStep` compiles the loss and its backward and
leaves the optimiser eager, because ``torch.optim``'s ``step`` breaks a graph on purpose; each
piece then pays ``torch.compile``'s fixed cost (guards, wrappers) and the TensorDict entry guards
every key. Here the step is one function that dynamo traces whole (``fullgraph=True``, with
``torch._dynamo.config.trace_autograd_ops`` on while it is called, so that ``autograd.grad`` is
part of the graph), and Adam is written as tensor ops (:func:`adam_update`) on the state tensors
that ``torch.optim.Adam`` keeps: its ``state_dict`` is the same, so a checkpoint taken on either
path resumes on the other.

The gradient clip is ``torch.nn.utils.clip_grad_norm_``'s rule,

.. math::  g \\leftarrow g \\cdot \\min\\left(1, \\frac{c}{\\lVert g \\rVert_2 + 10^{-6}}\\right),
           \\qquad \\lVert g \\rVert_2 = \\Big(\\sum_k \\lVert g_k \\rVert_2^2\\Big)^{1/2},

and Adam (Kingma and Ba, 2015, in PyTorch's form: no weight decay, no AMSGrad) is

.. math::

    m \\leftarrow \\beta_1 m + (1 - \\beta_1) g, \\qquad
    v \\leftarrow \\beta_2 v + (1 - \\beta_2) g^2, \\qquad
    \\theta \\leftarrow \\theta - \\frac{\\eta}{1 - \\beta_1^t}
        \\frac{m}{\\sqrt{v} / \\sqrt{1 - \\beta_2^t} + \\epsilon} .

Given the agent's soft target updater (``target=``; :func:`soft_target` says which it takes),
the step ends with its update in the same graph, after Adam:

.. math::  \\theta' \\leftarrow \\theta' + \\tau (\\theta - \\theta') ,

TorchRL's ``SoftUpdate`` as ``torch._foreach_lerp_`` on the loss's own target tensors (DDPG's and
SAC's every step, TD3's masked by the delayed schedule's flag, as its actor's Adam is). DQN's hard
copy stays with the loop: it runs on one step in ``target_update_every``, and a masked copy in
the graph would move every parameter on every step.

What it does not do, and who does: sampling and the priority write stay with the caller, or with
:class:`~torchrl_impper.trainers.fused_replay.FusedReplayStep`, whose one graph draws from a tensor
sum tree, calls :meth:`FusedStep.learn` inline and writes the priorities back; the replay schedule
and any other target updater stay with the trainers' loop, at their own cadence.

TD3's delayed actor step (:class:`~torchrl_impper.trainers.td3.DelayedPolicyUpdates`: the
critics' Adam every step, the actor's every ``delay``-th) is in the graph too: the schedule's
flag for the coming step is a 0-d tensor the graph reads (:attr:`FusedStep.policy_due`, set before
each call, so its value does not recompile), and the actor's Adam is the same update masked by it
(:func:`adam_update`'s ``mask``: the moments, the step count and the parameters keep their values
where it is false, as when ``torch.optim.Adam.step`` is not called). The schedule's count moves
after the graph has run.
"""

from __future__ import annotations

import contextlib
import time
import types
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeGuard, cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_impper._torchrl_compat import compiled_graph_count, set_trace_autograd_ops
from torchrl_impper.objectives import ImpPERLoss
from torchrl_impper.trainers.targets import ForeachSoftUpdate
from torchrl_impper.trainers.td3 import DelayedPolicyUpdates, OnPolicySteps
from torchrl_impper.trainers.traced_values import TracedValues, compile_graph

CLIP_EPS = 1e-6  # torch.nn.utils.clip_grad_norm_'s offset of the total norm


def clip_to_total_norm(
    grads: Sequence[torch.Tensor], max_norm: float
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """``grads`` scaled by :math:`\\min(1, c / (\\lVert g \\rVert_2 + 10^{-6}))`, and the norm.

    >>> grads, norm = clip_to_total_norm([torch.tensor([3.0]), torch.tensor([4.0])], 1.0)
    >>> float(norm), [round(float(g), 4) for g in grads]
    (5.0, [0.6, 0.8])
    """
    norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
    scale = (max_norm / (norm + CLIP_EPS)).clamp(max=1.0)
    return [g * scale for g in grads], norm


def adam_update(
    params: list[torch.Tensor],
    grads: list[torch.Tensor],
    exp_avg: list[torch.Tensor],
    exp_avg_sq: list[torch.Tensor],
    steps: list[torch.Tensor],
    *,
    lr: float,
    beta1: float,
    beta2: float,
    eps: float,
    mask: torch.Tensor | None = None,
) -> None:
    """One Adam step of one parameter group, in place (the formula of the module docstring).

    ``steps`` are the 0-d step counters ``torch.optim.Adam`` keeps per parameter; they advance
    together, so the bias corrections are read from the first. ``mask``, a 0-d bool tensor, makes
    the step conditional without Python control flow: where it is false every tensor keeps its
    value (the update is computed and dropped); where true the values are the unmasked step's.

    >>> p, g = [torch.tensor([1.0])], [torch.tensor([0.5])]
    >>> m, v, t = [torch.zeros(1)], [torch.zeros(1)], [torch.tensor(0.0)]
    >>> adam_update(p, g, m, v, t, lr=0.1, beta1=0.9, beta2=0.999, eps=1e-8)
    >>> round(float(p[0]), 6), float(t[0])  # the first step moves by lr * sign(g)
    (0.9, 1.0)
    """
    for t in steps:
        t.add_(1.0 if mask is None else mask.to(t.dtype))
    step = steps[0].double()  # the bias corrections in float64, as torch.optim.Adam computes them
    step_size, root_correction = lr / (1.0 - beta1**step), torch.sqrt(1.0 - beta2**step)
    for p, g, m, v in zip(params, grads, exp_avg, exp_avg_sq, strict=True):  # one kernel compiled
        if mask is None:
            m.lerp_(g, 1.0 - beta1)
            v.mul_(beta2).addcmul_(g, g, value=1.0 - beta2)
            p.sub_(step_size * m / (v.sqrt() / root_correction + eps))
        else:  # the same arithmetic out of place; a never-stepped counter's 0 makes inf, dropped
            m_new = m.lerp(g, 1.0 - beta1)
            v_new = v.mul(beta2).addcmul(g, g, value=1.0 - beta2)
            p_new = p - step_size * m_new / (v_new.sqrt() / root_correction + eps)
            for old, new in ((m, m_new), (v, v_new), (p, p_new)):
                old.copy_(torch.where(mask, new, old))


# torch.optim.Adam's options this step implements, at the values it implements them for
ADAM_OPTIONS = {"weight_decay": 0, "amsgrad": False, "maximize": False, "differentiable": False}


def fusable(optimizer: object) -> TypeGuard[torch.optim.Optimizer | DelayedPolicyUpdates]:
    """Whether :class:`FusedStep` runs ``optimizer``'s kind: one ``torch.optim.Adam`` (DQN, DDPG,
    SAC; TorchRL's ``group_optimizers`` of Adams is one), or TD3's
    :class:`~torchrl_impper.trainers.td3.DelayedPolicyUpdates` of two. Its options are checked
    when the step is built."""
    if isinstance(optimizer, DelayedPolicyUpdates):
        return all(type(adam) is torch.optim.Adam for adam in (optimizer.critic, optimizer.actor))
    return type(optimizer) is torch.optim.Adam


def soft_target(updater: object, optimizer: object) -> tuple[ForeachSoftUpdate, bool] | None:
    """The soft updater :class:`FusedStep` runs in its graph for ``updater`` over ``optimizer``,
    with whether it is masked by the delayed schedule (TD3's target, which moves with its actor),
    or ``None`` for another updater (the loop steps it)."""
    if type(updater) is ForeachSoftUpdate:
        return updater, False
    if (
        isinstance(updater, OnPolicySteps)
        and updater.schedule is optimizer
        and type(updater.updater) is ForeachSoftUpdate
    ):
        return updater.updater, True
    return None


def _adam_parts(optimizer: Any) -> list[tuple[torch.optim.Adam, bool]]:
    """The Adams the step runs, each with whether it steps on the policy's delayed schedule only
    (TD3's actor), checked."""
    if not fusable(optimizer):
        raise TypeError(
            f"FusedStep runs torch.optim.Adam's update (or TD3's DelayedPolicyUpdates of two Adams), got "
            f"{type(optimizer).__name__}: use GradientStep for another optimiser."
        )
    # Adams, as fusable() checked; TD3's actor steps on the schedule
    given = (
        [(optimizer.critic, False), (optimizer.actor, True)]
        if isinstance(optimizer, DelayedPolicyUpdates)
        else [(optimizer, False)]
    )
    parts = [(cast(torch.optim.Adam, adam), delayed) for adam, delayed in given]
    for adam, _ in parts:
        for index, group in enumerate(adam.param_groups):
            for name, value in ADAM_OPTIONS.items():
                if group[name] != value:
                    raise ValueError(
                        f"FusedStep's Adam has no {name}: param group {index} sets {name}={group[name]!r}; "
                        f"use {name}={value!r} or GradientStep."
                    )
            if isinstance(group["lr"], torch.Tensor):
                raise ValueError(f"param group {index} has a tensor lr: FusedStep needs a float lr.")
    return parts


def _make_adam_state(optimizer: torch.optim.Optimizer) -> None:
    """The state tensors ``Adam`` makes at its first step, where a parameter has none: zero
    moments and a float32 step counter on the parameter's device. Called at the first step, so
    that a lazy module's parameters have their shapes by then."""
    for group in optimizer.param_groups:
        for p in group["params"]:
            if p.requires_grad and not optimizer.state.get(p):  # (get: the state is a defaultdict)
                optimizer.state[p] = {
                    "step": torch.zeros((), dtype=torch.float32, device=p.device),
                    "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                    "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                }


def _entry_batch(keys: tuple[NestedKey, ...], batch_size: int, leaves: Sequence[torch.Tensor]) -> TensorDict:
    """The batch a compiled graph rebuilds from its entry's plain tensors (one per key)."""
    batch = TensorDict({}, batch_size=[batch_size])
    for key, leaf in zip(keys, leaves, strict=True):
        batch.set(key, leaf)
    return batch


class CompileClock:
    """Wall seconds of the calls during which ``torch.compile`` traced and compiled (the first
    call of each graph, and any recompile), so that a rate measured over a run can leave them out
    and the run can say what compiling cost. A call compiled when dynamo's count of the graphs it
    made moved (:func:`~torchrl_impper._torchrl_compat.compiled_graph_count`; a graph read back
    from Inductor's disk cache is traced again and counts too)."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __call__(self, fn: Callable[..., Any], *args: Any) -> Any:
        graphs, start = compiled_graph_count(), time.perf_counter()
        out = fn(*args)
        if compiled_graph_count() != graphs:
            self.seconds += time.perf_counter() - start
        return out


class CompileClocks:
    """Several :class:`CompileClock`\\ s read as one (the learner's step and a compiled act): their
    summed ``seconds`` and the ``parts`` they time, named in the run's compile line."""

    def __init__(self, clocks: dict[str, CompileClock]) -> None:
        self.clocks = clocks

    @property
    def seconds(self) -> float:
        return sum(clock.seconds for clock in self.clocks.values())

    @property
    def parts(self) -> str:
        return " and ".join(self.clocks)


def own_code(function: Callable[..., Any]) -> types.FunctionType:
    """``function`` with a code object of its own. Dynamo keeps compiled graphs per code object
    and checks a call against each entry in turn: steps sharing one would look through each
    other's guards on every call and, past dynamo's recompile limit (eight), stop compiling."""
    assert isinstance(function, types.FunctionType)
    return types.FunctionType(
        function.__code__.replace(), function.__globals__, function.__name__, function.__defaults__
    )


class FusedStep:
    """One gradient step (loss, gradients, clip, Adam) as one ``torch.compile`` graph.

    Args:
        loss: the wrapped loss; its output keys ``loss_keys`` are summed for the gradient.
        optimizer: a ``torch.optim.Adam`` (or TorchRL's ``group_optimizers`` of several) over the
            parameters to train, without weight decay, AMSGrad or ``maximize``, or TD3's
            :class:`~torchrl_impper.trainers.td3.DelayedPolicyUpdates` of two such; their state
            is the one updated (and the schedule's count), so its ``state_dict`` checkpoints
            this step.
        loss_keys: the output keys summed for the gradient (``("loss",)`` for DQN).
        grad_clip: the max total gradient norm.

    Keyword Args:
        target: the agent's target updater, run at the graph's end where :func:`soft_target`
            takes it (:attr:`updates_target` then says so, and the caller does not step it);
            ``None`` (the default) or another updater: the caller steps it.
        compile: trace the step with ``torch.compile(fullgraph=True)``; ``False`` runs the same
            function eagerly (for debugging: same arithmetic, no fusion).
        mode: ``torch.compile``'s ``mode`` (``None``: its default; ``"reduce-overhead"``: CUDA
            graphs on a GPU).
        guards: ``"all"``, dynamo's guards; ``"tensors"``, its tensor and global-state guards
            only, with the step checking before each call that what it read from Python when
            traced is unchanged (:mod:`~.traced_values`; a change is refused, naming it).

    Calling it with a sampled batch (a TensorDict with the keys the loss reads) runs the step,
    writes the fresh :math:`|\\tilde\\delta|` into the batch under the loss's priority key (for
    ``rb.update_tensordict_priority(batch)``) and returns the loss's output TensorDict (detached).
    The graph's entry is the batch's leaves that the loss reads (``loss.in_keys``), as plain
    tensors: the other entries (``index``, timestamps) never reach the graph or its guards. The
    keys are fixed by the first batch; a later batch without one of them raises tensordict's
    ``KeyError`` before the step runs.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl.data import OneHot
        >>> spec = OneHot(2)
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["obs"], spec=spec)
        >>> inner = DQNLoss(actor, action_space=spec, delay_value=True)
        >>> loss = ImpPERLoss(inner, correction="none")
        >>> opt = torch.optim.Adam(inner.value_network_params.values(True, True), lr=1e-3)
        >>> step = FusedStep(loss, opt, ("loss",), grad_clip=10.0, compile=False)
        >>> batch = TensorDict(obs=torch.randn(4, 3), action=torch.eye(2)[[0, 1, 0, 1]],
        ...     next=TensorDict(obs=torch.randn(4, 3), reward=torch.ones(4, 1),
        ...     done=torch.zeros(4, 1, dtype=torch.bool), terminated=torch.zeros(4, 1, dtype=torch.bool)),
        ...     batch_size=[4])
        >>> out = step(batch)
        >>> batch["td_error"].shape, float(opt.state_dict()["state"][0]["step"])
        (torch.Size([4, 1]), 1.0)
    """

    def __init__(
        self,
        loss: ImpPERLoss,
        optimizer: torch.optim.Optimizer | DelayedPolicyUpdates,
        loss_keys: Sequence[str],
        grad_clip: float,
        *,
        target: object = None,
        compile: bool = True,
        mode: str | None = None,
        guards: str = "all",
    ) -> None:
        if not grad_clip > 0:
            raise ValueError(f"grad_clip must be > 0, got grad_clip={grad_clip}.")
        if guards != "all" and not compile:
            raise ValueError(f"guards={guards!r} filters the compiled graph's guards: pass compile=True.")
        self.loss = loss
        self.optimizer = optimizer
        self.parts = _adam_parts(optimizer)
        # each Adam's own list of groups (learn() reads lr, betas and eps from them), where
        # TracedValues sees their values and their lengths (a group added)
        self.groups = [adam.param_groups for adam, _ in self.parts]
        self.schedule = optimizer if isinstance(optimizer, DelayedPolicyUpdates) else None
        self.policy_due = torch.ones((), dtype=torch.bool)  # the graph's mask of the delayed Adam
        soft = None if target is None else soft_target(target, optimizer)
        self.target: ForeachSoftUpdate | None = None if soft is None else soft[0]
        self.target_delayed = soft is not None and soft[1]
        self.target_pairs: tuple[list[torch.Tensor], list[torch.Tensor]] = ([], [])  # fixed at the first call
        self.loss_keys = tuple(loss_keys)
        self.grad_clip = float(grad_clip)
        self.compiled, self.mode, self.guards = compile, mode, guards
        self.params: list[torch.Tensor] = []  # what Adam steps, read at the first call (lazy modules)
        self.entry_keys: tuple[NestedKey, ...] | None = None  # the entry's leaves, fixed at the first call
        self.fresh_keys: tuple[NestedKey, ...] | None = None  # td_error's, fixed at its first call
        step = types.MethodType(own_code(FusedStep.learn), self)
        self._fn: Callable[..., Any] = compile_graph(step, mode=mode, guards=guards) if compile else step
        fresh = types.MethodType(own_code(FusedStep.fresh), self)
        self._fresh_fn: Callable[..., Any] = (
            compile_graph(fresh, mode=mode, guards=guards) if compile else fresh
        )
        self.compile_clock = CompileClock()
        # what the graph read from Python, checked under guards="tensors": traced.check() refuses a
        # change (a caller checks before it changes anything); report_diagnostics is tracing()'s
        self.traced = TracedValues(
            self.traced_roots, skip=("report_diagnostics",), active=guards == "tensors"
        )

    @property
    def updates_target(self) -> bool:
        """Whether the graph runs the target update (the caller then does not step it)."""
        return self.target is not None

    def traced_roots(self) -> list[tuple[Any, ...]]:
        """What :meth:`learn` reads from Python (:class:`~.traced_values.TracedValues`): the
        step's settings, its loss's modules, the optimiser's parameter groups and what it steps."""
        return [("FusedStep", vars(self))]

    def learn(self, batch_size: int, *leaves: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The step on the entry's leaves (one per :attr:`entry_keys`), as the graph traces it:
        the loss's outputs (detached) and the fresh |td|. A larger compiled function calls it
        inline (:class:`~torchrl_impper.FusedReplayStep`)."""
        batch = _entry_batch(cast(tuple, self.entry_keys), batch_size, leaves)
        out = self.loss(batch)
        total = sum(out[key] for key in self.loss_keys)
        grads = torch.autograd.grad(total, self.params, allow_unused=True)
        with torch.no_grad():
            # a parameter the loss does not reach gets no update, as torch.optim skips grad=None
            used = [(p, g) for p, g in zip(self.params, grads, strict=True) if g is not None]
            clipped, _ = clip_to_total_norm([g for _, g in used], self.grad_clip)
            grad_of = {id(p): g for (p, _), g in zip(used, clipped, strict=True)}
            for adam, delayed in self.parts:
                for group in adam.param_groups:
                    params = [p for p in group["params"] if id(p) in grad_of]
                    states = [adam.state[p] for p in params]
                    beta1, beta2 = group["betas"]
                    adam_update(
                        params,
                        [grad_of[id(p)] for p in params],
                        [s["exp_avg"] for s in states],
                        [s["exp_avg_sq"] for s in states],
                        [s["step"] for s in states],
                        lr=group["lr"],
                        beta1=beta1,
                        beta2=beta2,
                        eps=group["eps"],
                        mask=self.policy_due if delayed else None,
                    )
            if self.target is not None:
                self._update_target()
        return {key: value.detach() for key, value in out.items()}, batch.get(self.loss.priority_key)

    def _update_target(self) -> None:
        """The soft target update (module docstring), masked by :attr:`policy_due` for TD3's:
        where the flag is false the targets keep their values, as when the updater is not stepped."""
        sources, targets = self.target_pairs
        weight = cast(ForeachSoftUpdate, self.target).weight
        if not self.target_delayed:
            torch._foreach_lerp_(targets, sources, weight)
            return
        for target, source in zip(targets, sources, strict=True):
            moved = torch.lerp(target, source, weight)
            target.copy_(torch.where(self.policy_due, moved, target))

    def fresh(self, batch_size: int, *leaves: torch.Tensor) -> torch.Tensor:
        """The loss's fresh ``|td|`` on :attr:`fresh_keys`' leaves, without gradient, as its graph
        traces it."""
        with torch.no_grad():
            return self.loss.td_error(_entry_batch(cast(tuple, self.fresh_keys), batch_size, leaves))

    def td_error(self, batch: TensorDictBase) -> torch.Tensor:
        """``loss.td_error(batch)`` as a second compiled graph over the entry's leaves, for a draw
        that runs the network every step (LaBER's candidates; :meth:`LaBERSchedule.use_td_error
        <torchrl_impper.LaBERSchedule.use_td_error>`; docs/results.md section 9i measures the step
        with it against the eager pass). Its entry is
        the leaves of the loss's inputs the first batch holds (:attr:`fresh_keys`; a stored
        batch has no ``priority_weight``, which the step's entry has); a lazy network gets its
        shapes from one eager pass first. Its compiled arithmetic may differ from the eager
        pass's in the last bits, as the step's does."""
        if self.fresh_keys is None:
            if any(isinstance(p, torch.nn.parameter.UninitializedParameter) for p in self.loss.parameters()):
                return self.loss.td_error(batch)
            held = set(batch.keys(True, True))
            self.fresh_keys = tuple(key for key in self.loss.in_keys if key in held)
        leaves = [batch.get(key) for key in self.fresh_keys]
        return self.compile_clock(self._fresh_fn, batch.batch_size[0], *leaves)

    def fix_entry(self, batch: TensorDictBase) -> None:
        """Fixes the entry's keys (the loss's inputs ``batch`` holds; DDPG lists next actions it
        does not) and what Adam steps, once a lazy module has its shapes (a forward without
        gradient on the batch materialises it), and makes Adam's state. The first call does it;
        :meth:`reset_entry` undoes the keys."""
        held = set(batch.keys(True, True))
        keys = tuple(key for key in self.loss.in_keys if key in held)
        if any(isinstance(p, torch.nn.parameter.UninitializedParameter) for p in self.loss.parameters()):
            with torch.no_grad():
                self.loss(batch.clone())
        # what torch.optim.Adam would step: a tensor that needs no gradient never gets one
        adams = [adam for adam, _ in self.parts]
        self.params = [
            p for adam in adams for group in adam.param_groups for p in group["params"] if p.requires_grad
        ]
        for adam in adams:
            _make_adam_state(adam)
        if self.target is not None:
            self.target_pairs = self.target.tensor_pairs()
        self.entry_keys = keys

    @contextlib.contextmanager
    def tracing(self) -> Iterator[None]:
        """The settings the graph is traced and run under: dynamo traces ``autograd.grad`` into it,
        and the loss computes its diagnostics whatever its ``report_diagnostics`` says, so that the
        step is one graph (a flag dynamo guards on would make two, each compiled; the diagnostics
        are a few reductions over the batch inside it). Both are put back after the call. With
        TD3's schedule, :attr:`policy_due` is set for the coming step before the call, and the
        schedule counts the step after a call that returned (a refused one leaves it)."""
        before, reported = set_trace_autograd_ops(True), self.loss.report_diagnostics
        if self.schedule is not None:
            self.policy_due.fill_(self.schedule.policy_due_next)
        self.loss.report_diagnostics = True
        try:
            yield
        finally:
            self.loss.report_diagnostics = reported
            set_trace_autograd_ops(before)
        if self.schedule is not None:
            self.schedule.count_step()

    def reset_entry(self) -> None:
        """Forgets the entry's keys: a first batch the loss refused does not fix the next one's."""
        self.entry_keys = None

    def __call__(self, batch: TensorDictBase) -> TensorDict:
        first = self.entry_keys is None
        if first:
            self.fix_entry(batch)
        leaves = [batch.get(key) for key in cast(tuple, self.entry_keys)]
        self.traced.verify()
        try:
            with self.tracing():
                out, abs_td = self.compile_clock(self._fn, batch.batch_size[0], *leaves)
        except BaseException:
            if first:
                self.reset_entry()
            raise
        self.traced.after_call()
        batch.set(self.loss.priority_key, abs_td)
        return TensorDict(out, batch_size=[])
