"""Double DQN: Q-network, epsilon-greedy exploration, TorchRL's DQNLoss and HardUpdate.

The environment's kind (:class:`~torchrl_impper.envs.EnvKind`) gives the Q-network
(:mod:`torchrl_impper.envs.networks`: an MLP, the Nature CNN, MinAtar's network, Schaul et al.'s
linear Q), the key it reads and, for Atari, the key that ends the bootstrap (``end-of-life``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import Categorical, OneHot
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_impper.envs import env_kind
from torchrl_impper.trainers.agent import Agent, LossWrapper, adam, annealing_step
from torchrl_impper.trainers.fused_step import CompileClock
from torchrl_impper.trainers.targets import ForeachHardUpdate


def q_network(cfg, env: EnvBase) -> nn.Module:
    """The Q-network of ``cfg.env``'s kind (:attr:`EnvKind.q_network <torchrl_impper.envs.EnvKind>`)."""
    kind = env_kind(cfg.env)
    return kind.q_network(env, kind.observation_key, env.action_spec.space.n, cfg.algo.hidden)


def make_dqn_agent(cfg, env: EnvBase, wrap_loss: LossWrapper) -> Agent:
    """``wrap_loss``: the replay scheme's loss correction (``cfg.replay.loss`` instantiated), called
    with TorchRL's ``DQNLoss``."""
    if not isinstance(env.action_spec, (OneHot, Categorical)):
        raise ValueError(
            f"algo=dqn needs a discrete action space, but {cfg.env.name} has "
            f"{type(env.action_spec).__name__} actions: use algo=ddpg."
        )
    algo, kind = cfg.algo, env_kind(cfg.env)
    network = q_network(cfg, env)
    actor = QValueActor(network, in_keys=[kind.observation_key], spec=env.action_spec)
    actor(env.fake_tensordict())  # materialise lazy layers
    greedy = EGreedyModule(
        env.action_spec, eps_init=algo.eps_start, eps_end=algo.eps_end, annealing_num_steps=algo.eps_frames
    )
    inner = DQNLoss(
        actor,
        loss_function=algo.loss_function,
        delay_value=True,
        double_dqn=algo.double_dqn,
        action_space=env.action_spec,
    )
    if kind.done_key is not None:  # Atari: a lost life ends the bootstrap, not the episode
        inner.set_keys(done=kind.done_key, terminated=kind.done_key)
    inner.make_value_estimator(gamma=algo.gamma)
    loss = wrap_loss(inner)
    return Agent(
        loss=loss,
        policy=TensorDictSequential(actor, greedy),
        greedy_policy=actor,
        exploration_step=annealing_step(greedy),
        # TorchRL's HardUpdate copies when its counter reaches the interval, i.e. every interval+1 steps
        target_updater=ForeachHardUpdate(inner, value_network_update_interval=algo.target_update_every - 1),
        optimizer=adam(inner.value_network_params.values(True, True), algo),
        loss_keys=("loss",),
        grad_clip=algo.grad_clip,
        act=EpsilonGreedyAct(network, greedy),
    )


class EpsilonGreedyAct:
    """The exploration policy ``TensorDictSequential(QValueActor(network), explore)`` as an
    :class:`~.frame_collector.Act` returning the action's index: :math:`a = \\arg\\max_a Q(s, a)`,
    replaced by a uniform action with probability :math:`\\epsilon` (``explore.eps``, annealed by
    ``explore.step``). It draws from torch's RNG as ``EGreedyModule`` does, ``torch.rand(())`` then
    the spec's ``torch.randint(n, ())``, so both give the same actions from the same RNG state. It
    carries no state and returns none of ``QValueActor``'s other outputs."""

    discrete = True
    outputs: tuple[str, ...] = ()
    compile_clock: CompileClock | None = None  # eager

    def __init__(self, network: nn.Module, explore: EGreedyModule) -> None:
        self.network, self.explore = network, explore
        self.actions = int(explore.spec["action"].space.n)

    def __call__(
        self, observation: torch.Tensor, state: TensorDictBase, first: bool
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        greedy = self.network(observation).argmax(-1)
        uniform = torch.rand(()) < self.explore.eps
        return torch.where(uniform, torch.randint(self.actions, ()), greedy), {}
