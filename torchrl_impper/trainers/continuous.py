"""The networks DDPG, TD3 and SAC share: an MLP critic ``Q(s, a)`` and a tanh-squashed MLP actor."""

from __future__ import annotations

from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.envs import EnvBase
from torchrl.modules import MLP, TanhModule, ValueOperator


def bounded_action_spec(cfg, env: EnvBase) -> Bounded:
    """The env's action spec, refused unless continuous and bounded (the algorithms squash into it)."""
    spec = env.action_spec
    if not isinstance(spec, Bounded) or not spec.dtype.is_floating_point:
        raise ValueError(
            f"algo={cfg.algo.name} needs a continuous (bounded) action space, but {cfg.env.name} has "
            f"{type(spec).__name__} actions: use algo=dqn."
        )
    return spec


def q_critic(hidden: list[int], key: str) -> ValueOperator:
    """``Q(s, a)``: an MLP over the concatenated observation (under ``key``) and action."""
    return ValueOperator(
        MLP(out_features=1, num_cells=hidden, activation_class=nn.ReLU), in_keys=[key, "action"]
    )


def deterministic_actor(spec: Bounded, hidden: list[int], key: str) -> TensorDictSequential:
    """``a = squash(MLP(s))`` into the action bounds (DDPG, TD3); ``s`` under ``key``."""
    return TensorDictSequential(
        TensorDictModule(
            MLP(out_features=spec.shape[-1], num_cells=hidden, activation_class=nn.ReLU),
            in_keys=[key],
            out_keys=["param"],
        ),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=spec),
    )
