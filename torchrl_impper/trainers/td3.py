"""TD3 (Fujimoto et al. 2018): DDPG's networks with two critics, target policy smoothing and
delayed policy updates; Gaussian exploration noise; TorchRL's TD3Loss and SoftUpdate.

Delayed updates (Algorithm 1): the critics step at every gradient step, the actor and the target
networks at every ``policy_delay``-th. The loop sums both losses and takes one gradient: the
actor loss reads detached critic parameters, so the critics' gradients are those of their own
loss; on the steps between policy updates the actor's gradient is computed and dropped. Compiled,
the step is :class:`~torchrl_impper.trainers.fused_step.FusedStep`'s one graph, the actor's Adam
masked by the schedule; eager, :class:`~torchrl_impper.trainers.update.GradientStep` calls
:meth:`DelayedPolicyUpdates.step`.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss

from torchrl_impper.envs import env_kind
from torchrl_impper.trainers.agent import Agent, LossWrapper, adam
from torchrl_impper.trainers.continuous import bounded_action_spec, deterministic_actor, q_critic
from torchrl_impper.trainers.targets import ForeachSoftUpdate


class DelayedPolicyUpdates:
    """TD3's optimiser: the critic's Adam every step, the actor's every ``delay``-th.

    :attr:`target_updater` steps the wrapped target updater on the same steps as the actor.
    ``state_dict`` holds both optimisers and the step count, so a resumed run keeps the phase.
    """

    def __init__(
        self,
        critic: torch.optim.Optimizer,
        actor: torch.optim.Optimizer,
        target_updater: SoftUpdate,
        delay: int,
    ) -> None:
        if delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {delay}.")
        self.critic, self.actor, self.delay = critic, actor, int(delay)
        self.steps = 0
        self.target_updater = OnPolicySteps(self, target_updater)

    @property
    def policy_due(self) -> bool:
        """Whether the latest :meth:`step` updated the actor."""
        return self.steps % self.delay == 0

    @property
    def policy_due_next(self) -> bool:
        """Whether the next :meth:`step` updates the actor."""
        return (self.steps + 1) % self.delay == 0

    def step(self) -> None:
        due = self.policy_due_next
        self.critic.step()
        if due:
            self.actor.step()
        self.count_step()

    def count_step(self) -> None:
        """Counts a step taken: by :meth:`step`, or by a fused step that ran both Adams itself."""
        self.steps += 1

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.critic.zero_grad(set_to_none=set_to_none)
        self.actor.zero_grad(set_to_none=set_to_none)

    def state_dict(self) -> dict[str, Any]:
        return {"critic": self.critic.state_dict(), "actor": self.actor.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.critic.load_state_dict(state["critic"])
        self.actor.load_state_dict(state["actor"])
        self.steps = int(state["steps"])


class OnPolicySteps:
    """A target updater that steps only after an actor update of its :class:`DelayedPolicyUpdates`."""

    def __init__(self, schedule: DelayedPolicyUpdates, updater: SoftUpdate) -> None:
        self.schedule, self.updater = schedule, updater

    def step(self) -> None:
        if self.schedule.policy_due:
            self.updater.step()

    def state_dict(self) -> dict[str, Any]:
        return self.updater.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.updater.load_state_dict(state)


def make_td3_agent(cfg, env: EnvBase, wrap_loss: LossWrapper) -> Agent:
    algo, spec = cfg.algo, bounded_action_spec(cfg, env)
    hidden, key = list(algo.hidden), env_kind(cfg.env).observation_key
    actor, critic = deterministic_actor(spec, hidden, key), q_critic(hidden, key)
    critic(actor(env.fake_tensordict()))  # materialise lazy layers
    noise = AdditiveGaussianModule(  # constant sigma (the TD3 paper's N(0, 0.1) on a [-1, 1] action)
        spec, sigma_init=algo.exploration_noise, sigma_end=algo.exploration_noise, annealing_num_steps=1
    )
    inner = TD3Loss(
        actor,
        critic,
        action_spec=spec,
        num_qvalue_nets=algo.num_critics,
        policy_noise=algo.policy_noise,
        noise_clip=algo.noise_clip,
        loss_function=algo.loss_function,
        delay_actor=True,
        delay_qvalue=True,
    )
    inner.make_value_estimator(gamma=algo.gamma)
    loss = wrap_loss(inner, weight_actor=algo.weight_actor)
    optimizer = DelayedPolicyUpdates(
        critic=adam(inner.qvalue_network_params.values(True, True), algo),
        actor=adam(inner.actor_network_params.values(True, True), algo, lr=algo.actor_lr),
        target_updater=ForeachSoftUpdate(inner, tau=algo.target_tau),
        delay=algo.policy_delay,
    )
    return Agent(
        loss=loss,
        policy=TensorDictSequential(actor, noise),
        greedy_policy=actor,
        exploration_step=lambda frames: None,  # constant noise
        target_updater=optimizer.target_updater,
        optimizer=optimizer,
        loss_keys=("loss_actor", "loss_qvalue"),
        grad_clip=algo.grad_clip,
    )
