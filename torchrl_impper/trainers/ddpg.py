"""DDPG: MLP actor (tanh-squashed to the action bounds) and critic, Ornstein-Uhlenbeck
exploration, TorchRL's DDPGLoss and SoftUpdate."""

from __future__ import annotations

from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import OrnsteinUhlenbeckProcessModule
from torchrl.objectives import DDPGLoss, group_optimizers

from torchrl_impper.envs import env_kind
from torchrl_impper.trainers.agent import Agent, LossWrapper, adam
from torchrl_impper.trainers.continuous import bounded_action_spec, deterministic_actor, q_critic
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
        exploration_step=noise.step,
        target_updater=ForeachSoftUpdate(inner, tau=algo.target_tau),
        optimizer=optimizer,
        loss_keys=("loss_actor", "loss_value"),
        grad_clip=algo.grad_clip,
    )
