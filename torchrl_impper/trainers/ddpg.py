"""DDPG: MLP actor (tanh-squashed to the action bounds) and critic, Ornstein-Uhlenbeck
exploration, TorchRL's DDPGLoss and SoftUpdate."""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import expand_as_right
from torchrl.envs import EnvBase
from torchrl.modules import OrnsteinUhlenbeckProcessModule, TanhModule
from torchrl.objectives import DDPGLoss, group_optimizers

from torchrl_impper.envs import env_kind
from torchrl_impper.trainers.agent import Agent, LossWrapper, adam, annealing_step
from torchrl_impper.trainers.continuous import bounded_action_spec, deterministic_actor, q_critic
from torchrl_impper.trainers.fused_step import CompileClock, own_code
from torchrl_impper.trainers.targets import ForeachSoftUpdate


def make_ddpg_agent(cfg, env: EnvBase, wrap_loss: LossWrapper) -> Agent:
    """``wrap_loss``: the replay scheme's loss correction (``cfg.replay.loss`` instantiated), called
    with TorchRL's ``DDPGLoss`` and ``weight_actor``."""
    algo, spec = cfg.algo, bounded_action_spec(cfg, env)
    hidden, key = list(algo.hidden), env_kind(cfg.env).observation_key
    actor, critic = deterministic_actor(spec, hidden, key), q_critic(hidden, key)
    critic(actor(env.fake_tensordict()))  # materialise lazy layers
    # TorchRL's OU scale eps falls linearly from 1 to 0.1 over noise_frames env steps; null keeps
    # it at 1 (the paper's OU process, Table 2, is not annealed)
    annealed = algo.noise_frames is not None
    noise = OrnsteinUhlenbeckProcessModule(
        spec,
        sigma=algo.ou_sigma,
        theta=algo.ou_theta,
        eps_end=0.1 if annealed else 1.0,
        annealing_num_steps=algo.noise_frames if annealed else 1,
    )
    inner = DDPGLoss(actor, critic, loss_function=algo.loss_function, delay_actor=True, delay_value=True)
    inner.make_value_estimator(gamma=algo.gamma)
    loss = wrap_loss(inner, weight_actor=algo.weight_actor)
    optimizer = group_optimizers(
        adam(inner.actor_network_params.values(True, True), algo, lr=algo.actor_lr),
        adam(inner.value_network_params.values(True, True), algo),
    )
    return Agent(
        loss=loss,
        policy=TensorDictSequential(actor, noise),
        greedy_policy=actor,
        exploration_step=annealing_step(noise),
        target_updater=ForeachSoftUpdate(inner, tau=algo.target_tau),
        optimizer=optimizer,
        loss_keys=("loss_actor", "loss_value"),
        grad_clip=algo.grad_clip,
        act=OrnsteinUhlenbeckAct(actor, noise, compile=cfg.compile.compile),
    )


class OrnsteinUhlenbeckAct:
    """DDPG's exploration policy ``TensorDictSequential(actor, noise)`` as an
    :class:`~.frame_collector.Act` (the actor of
    :func:`~torchrl_impper.trainers.continuous.deterministic_actor`, TorchRL's
    ``OrnsteinUhlenbeckProcessModule``), in the modules' own arithmetic and order:

    .. math::

        u = \\mathrm{MLP}(s), \\quad \\mu(s) = l + (h - l)\\,\\frac{\\tanh u + 1}{2}, \\quad
        x_t = x_{t-1} + \\theta (m - x_{t-1})\\,\\Delta t + \\sigma_n \\sqrt{\\Delta t}\\,\\xi_t, \\quad
        a = \\mathrm{clamp}(\\mu(s) + \\epsilon\\, x_t,\\ l, h),

    with ``TanhModule``'s bounds ``l, h``, the process's ``theta``, mean ``m``, ``dt`` and
    ``x0`` (``x`` is kept less ``x0``), its ``sigma_n = current_sigma(n)`` after ``n`` steps,
    ``\\xi_t`` one ``torch.randn_like`` draw (the module's one draw a frame), ``epsilon`` the
    module's ``eps`` (annealed by its ``step``), ``x`` and ``n`` reset to 0 on an episode's first
    frame, and the safe module's projection into the spec (a clamp, which leaves an action inside
    the bounds as it is). ``x`` and ``n`` live in the carried ``state`` under the module's keys
    (``_ou_prev_noise``, ``_ou_steps``), as the TensorDict policy keeps them, so a checkpoint of
    either resumes the other. It returns ``u`` as ``"param"``, which the policy's batch holds.

    With ``compile=True`` the arithmetic from the observation to the action (the network, the
    squash, the OU step and the clamp) is one ``torch.compile`` graph, its entry the observation,
    the carried ``x`` and ``n`` and the frame's draw :math:`\\xi_t`, which is made eagerly before
    it (the network draws nothing, so torch's RNG gives the same draw as in the modules' order).
    A compiled kernel may round differently from the eager modules in the last bits; eager
    (``compile=False``, the default) the actions are TorchRL's bit for bit.
    """

    discrete = False
    outputs: tuple[str, ...] = ("param",)

    def __init__(
        self, actor: TensorDictSequential, noise: OrnsteinUhlenbeckProcessModule, *, compile: bool = False
    ) -> None:
        parts = list(actor.module)
        if (
            len(parts) != 2
            or not isinstance(parts[0], TensorDictModule)
            or not isinstance(parts[1], TanhModule)
            or list(parts[1].out_keys) != ["action"]
            or parts[1].clamp
            or noise.ou.key not in ("action", ("action",))
            or not noise.safe
        ):
            raise ValueError(
                "OrnsteinUhlenbeckAct takes deterministic_actor's TensorDictSequential(TensorDictModule, "
                "TanhModule(out_keys=['action'], clamp=False)) and a safe OU module on 'action', got "
                f"{[type(part).__name__ for part in parts]} and an OU module on {noise.ou.key!r} "
                f"(safe={noise.safe}): call the TensorDict policy (act=None) for other modules."
            )
        self.network, self.noise, self.ou = parts[0].module, noise, noise.ou
        self.low, self.high = parts[1].action_low, parts[1].action_high
        bounds = noise.spec["action"].space
        self.spec_low, self.spec_high = bounds.low, bounds.high
        self.compile_clock = CompileClock() if compile else None  # the compile's seconds, for the run's line
        arithmetic = types.MethodType(own_code(OrnsteinUhlenbeckAct.arithmetic), self)
        self._arithmetic: Callable[..., Any] = (
            torch.compile(arithmetic, fullgraph=True) if compile else arithmetic
        )

    @property
    def compiled(self) -> bool:
        return self.compile_clock is not None

    def arithmetic(
        self, observation: torch.Tensor, prev: torch.Tensor, steps: torch.Tensor, draw: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The action, ``u`` and the process's new ``x`` (less ``x0``) for one frame, given the
        carried ``x`` (less ``x0``), ``n`` and the frame's standard normal draw (class docstring)."""
        ou = self.ou
        param = self.network(observation)
        action = self.low + (self.high - self.low) * (param.tanh() + 1) / 2
        prev = prev + ou.x0
        x = (
            prev
            + ou.theta * (ou.mu - prev) * ou.dt
            + ou.current_sigma(expand_as_right(steps, prev)) * math.sqrt(ou.dt) * draw
        )
        action = torch.clamp(action + self.noise.eps * x, self.spec_low, self.spec_high)
        return action, param, x - ou.x0

    def __call__(
        self, observation: torch.Tensor, state: TensorDictBase, first: bool
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        ou = self.ou
        if first or ou.steps_key not in state.keys():
            prev, steps = torch.zeros(self.spec_low.shape), torch.zeros((), dtype=torch.long)
        else:
            prev, steps = state.get(ou.noise_key), state.get(ou.steps_key)
        draw = torch.randn_like(prev)  # the OU module's one draw a frame (the network draws none)
        if self.compile_clock is not None:
            action, param, x = self.compile_clock(self._arithmetic, observation, prev, steps, draw)
        else:
            action, param, x = self._arithmetic(observation, prev, steps, draw)
        state.set(ou.noise_key, x)
        state.set(ou.steps_key, steps + 1)
        return action, {"param": param}
