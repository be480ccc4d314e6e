"""The MinAtar env group: specs of the five games, a rollout, seeding, and the paper's Q-network."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn
from torchrl.envs.utils import check_env_specs

from tests.integration.helpers import CONFIGS
from torchrl_impper.envs import MINATAR_GAMES, make_env
from torchrl_impper.trainers.config import EnvConfig
from torchrl_impper.trainers.dqn import q_network

CHANNELS = {"asterix": 4, "breakout": 4, "freeway": 7, "seaquest": 10, "space_invaders": 6}


def env_config(name: str):
    return OmegaConf.merge(OmegaConf.structured(EnvConfig), OmegaConf.load(CONFIGS / "env" / f"{name}.yaml"))


def test_the_configs_cover_the_five_games():
    assert sorted(CHANNELS) == sorted(MINATAR_GAMES)
    for game, gym_id in MINATAR_GAMES.items():
        cfg = env_config(f"minatar_{game}")
        assert (cfg.name, cfg.kind) == (gym_id, "minatar")


@pytest.mark.parametrize("game", sorted(CHANNELS))
def test_specs_and_a_rollout(game):
    env = make_env(env_config(f"minatar_{game}"), seed=0)
    check_env_specs(env)
    obs_spec = env.observation_spec["observation"]
    assert obs_spec.shape == (CHANNELS[game], 10, 10) and obs_spec.dtype == torch.float32
    assert env.action_spec.space.n == 6  # the full action set (-v0), as in the paper
    rollout = env.rollout(200, break_when_any_done=False)
    obs = rollout["observation"]
    assert obs.shape == (200, CHANNELS[game], 10, 10)
    assert set(obs.unique().tolist()) <= {0.0, 1.0} and obs.any()
    for key in ("done", "terminated", "truncated"):
        assert rollout["next", key].shape == (200, 1) and rollout["next", key].dtype == torch.bool
    assert {"episode_reward", "step_count"} <= set(rollout["next"].keys())


def rollout_with(seed: int, game: str = "breakout"):
    env = make_env(env_config(f"minatar_{game}"), seed=seed)
    torch.manual_seed(123)  # the random actions: the same in every rollout
    return env.rollout(300, break_when_any_done=False)


def test_set_seed_makes_the_game_and_its_sticky_actions_reproducible():
    first, again, other = rollout_with(0), rollout_with(0), rollout_with(1)
    assert torch.equal(first["action"], other["action"])  # same actions ...
    assert torch.equal(first["next", "observation"], again["next", "observation"])
    assert torch.equal(first["next", "reward"], again["next", "reward"])
    assert not torch.equal(first["next", "observation"], other["next", "observation"])  # ... other seed


@pytest.mark.parametrize("game", ["breakout", "seaquest"])
def test_the_q_network_is_the_papers(game):
    """Young & Tian (2019): conv 3x3, 16 filters, stride 1, ReLU; dense 128, ReLU; linear to 6."""
    cfg = OmegaConf.create({"env": env_config(f"minatar_{game}"), "algo": {"hidden": [64, 64]}})
    env = make_env(cfg.env, seed=0)
    net = q_network(cfg, env)
    layers = [m for m in net.modules() if isinstance(m, nn.Conv2d | nn.Linear)]
    conv, hidden, out = layers
    assert (conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding) == (
        CHANNELS[game],
        16,
        (3, 3),
        (1, 1),
        (0, 0),
    )
    assert (hidden.in_features, hidden.out_features) == (16 * 8 * 8, 128)
    assert (out.in_features, out.out_features) == (128, 6)
    assert sum(isinstance(m, nn.ReLU) for m in net.modules()) == 2
    q = net(env.reset()["observation"].unsqueeze(0))
    assert q.shape == (1, 6)
