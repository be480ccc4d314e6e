"""SAC (Haarnoja et al. 2018, v2: no state-value network): a tanh-Gaussian MLP actor, two MLP
critics with soft target updates, automatic entropy tuning; TorchRL's SACLoss and SoftUpdate.

Exploration is the policy's own sampling; evaluation takes the distribution's deterministic
mode (``ExplorationType.DETERMINISTIC``).
"""

from __future__ import annotations

from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, group_optimizers

from torchrl_impper.envs import env_kind
from torchrl_impper.trainers.agent import Agent, LossWrapper, adam
from torchrl_impper.trainers.continuous import bounded_action_spec, q_critic
from torchrl_impper.trainers.targets import ForeachSoftUpdate


def make_sac_agent(cfg, env: EnvBase, wrap_loss: LossWrapper) -> Agent:
    algo, spec = cfg.algo, bounded_action_spec(cfg, env)
    hidden, key = list(algo.hidden), env_kind(cfg.env).observation_key
    net = nn.Sequential(
        MLP(out_features=2 * spec.shape[-1], num_cells=hidden, activation_class=nn.ReLU),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=[key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high, "tanh_loc": False},
        default_interaction_type=InteractionType.RANDOM,
    )
    critic = q_critic(hidden, key)
    critic(actor(env.fake_tensordict()))  # materialise lazy layers
    inner = SACLoss(
        actor,
        critic,
        num_qvalue_nets=algo.num_critics,
        loss_function=algo.loss_function,
        alpha_init=algo.alpha_init,
        action_spec=spec,
        delay_qvalue=True,
    )
    inner.make_value_estimator(gamma=algo.gamma)
    # TorchRL registers the target-entropy buffer at the property's first read: read it now, so
    # that the compiled step is traced with it (else the first read outside it re-traces the step)
    inner.target_entropy  # noqa: B018
    loss = wrap_loss(inner, weight_actor=algo.weight_actor)
    optimizer = group_optimizers(
        adam(inner.actor_network_params.values(True, True), algo, lr=algo.actor_lr),
        adam(inner.qvalue_network_params.values(True, True), algo),
        adam([inner.log_alpha], algo),
    )
    return Agent(
        loss=loss,
        policy=actor,
        greedy_policy=actor,
        exploration_step=lambda frames: None,  # the policy samples: no schedule to advance
        target_updater=ForeachSoftUpdate(inner, tau=algo.target_tau),
        optimizer=optimizer,
        loss_keys=("loss_actor", "loss_qvalue", "loss_alpha"),
        grad_clip=algo.grad_clip,
    )
