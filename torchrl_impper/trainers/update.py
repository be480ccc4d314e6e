"""One gradient step of the learner: eager, compiled in pieces, or fused into one graph.

::

    out = loss(batch)                      # ImpPERLoss over TorchRL's loss: u_j l_j, |delta_j|
    sum(out[k] for k in loss_keys).backward()
    clip_grad_norm_(params, grad_clip)
    optimizer.step(); optimizer.zero_grad(set_to_none=True)

:func:`learner_step` picks the trainers' step. With ``compile.compile=true`` and Adam over
every trained parameter (DQN, DDPG, SAC; TD3's two, its actor's on the delayed schedule) it is
:class:`~.fused_step.FusedStep`: the four lines as one ``torch.compile`` graph, Adam included.
Otherwise it is :class:`GradientStep`: with ``compile.compile=true`` and another optimiser the
first three lines run through ``torch.compile`` and the optimiser stays eager; with
``compile.compile=false`` all of it is eager, in PyTorch's fused Adam kernel
(:func:`~torchrl_impper.trainers.agent.adam`). TorchRL's ``sota-implementations`` compile
their update under the same ``compile.compile`` / ``compile.compile_mode`` keys. The schedule
and the target update stay outside the graph; so do sampling and the priority write, except
where ``replay.tree`` puts them inside it (:class:`~.fused_replay.FusedReplayStep`, built by
:func:`~.build.build` around the :class:`~.fused_step.FusedStep`). The compiled
``GradientStep`` keeps one graph per value of ``loss.report_diagnostics`` (the step before a log
computes the diagnostics); :class:`~.fused_step.FusedStep` computes them on every step, inside
its one graph.

What compiling changes: the same arithmetic in fused kernels, so values differ from the eager
step's by float rounding (within ``rtol=1e-5`` after six steps,
``tests/integration/test_compiled_update.py``); the noise TD3's and SAC's losses draw may differ
from eager's (Inductor makes its own random numbers unless ``torch._inductor.config.fallback_random``).
A compiled DQN run resumes exactly (``tests/integration/test_resume.py``); TD3's and SAC's are
not tested that way.
The first steps trace and compile (seconds to a minute on a CPU; Inductor caches the result on
disk for later runs).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_impper.trainers.agent import Agent
from torchrl_impper.trainers.fused_step import CompileClock, FusedStep, fusable


class GradientStep:
    """Calls the learner's update on a batch and returns the loss's output TensorDict.

    Args:
        agent: the algorithm's parts (its loss, optimiser, ``loss_keys`` and ``grad_clip``).
        compile: run the update through ``torch.compile``.
        mode: ``torch.compile``'s ``mode`` (``None``: its default).
    """

    updates_target = False  # the loop steps the agent's target updater after it

    def __init__(self, agent: Agent, *, compile: bool = False, mode: str | None = None) -> None:
        self.agent = agent
        self.params = list(agent.loss.parameters())
        self.compiled = compile
        self._backward = torch.compile(self.backward, mode=mode) if compile else self.backward
        self.compile_clock = CompileClock()

    def backward(self, batch: TensorDictBase) -> Any:
        """The loss on ``batch``, its gradients, clipped to ``grad_clip``; returns the output."""
        out = self.agent.loss(batch)
        sum(out[key] for key in self.agent.loss_keys).backward()
        torch.nn.utils.clip_grad_norm_(self.params, self.agent.grad_clip)
        return out

    def __call__(self, batch: TensorDictBase) -> Any:
        out = self.compile_clock(self._backward, batch)
        self.agent.optimizer.step()
        self.agent.optimizer.zero_grad(set_to_none=True)
        return out


def learner_step(
    agent: Agent, *, compile: bool, mode: str | None = None, guards: str = "all"
) -> GradientStep | FusedStep:
    """The trainers' step: compiled, the whole step as one graph (:class:`FusedStep`) where it
    runs the agent's optimiser (:func:`~.fused_step.fusable`: DQN's, DDPG's, SAC's and TD3's),
    else the compiled loss and backward with the optimiser eager; eager, :class:`GradientStep`
    (PyTorch's fused Adam kernel, the arithmetic of the runs made before the fused step).
    ``guards`` is :class:`FusedStep`'s; the other steps refuse any but ``"all"``."""
    if compile and fusable(agent.optimizer):
        loss, optimizer = agent.loss, agent.optimizer
        return FusedStep(
            loss,
            optimizer,
            agent.loss_keys,
            agent.grad_clip,
            target=agent.target_updater,
            mode=mode,
            guards=guards,
        )
    if guards != "all":
        raise ValueError(
            f"guards={guards!r} filters the fused step's guards; this agent runs GradientStep (an optimiser "
            f"FusedStep does not run, or compile={compile}): use guards='all'."
        )
    return GradientStep(agent, compile=compile, mode=mode)
