"""``make_env``: a gymnasium environment through TorchRL's ``GymEnv``, with the transforms of its kind.

Each ``env.kind`` is one :class:`EnvKind` in :data:`ENV_MAKERS`: the keyword arguments its
``GymEnv`` takes (registering the gymnasium ids it needs), its transforms, and the key the
networks read. Every environment then gets ``InitTracker`` (resets the OU noise), ``RewardSum``
and ``StepCounter``.

* ``classic`` / ``mujoco``: ``DoubleToFloat``.
* ``atari`` (ale-py; ROMs ship with it): the standard DQN preprocessing from TorchRL transforms, on
  ``frameskip=1, repeat_action_probability=0`` ALE environments: ``NoopResetEnv(noop_max)``,
  action repeat ``frame_skip`` (``GymEnv(frame_skip=...)``, rewards summed), ``ToTensorImage``,
  ``GrayScale``, ``Resize(84, 84)``, :class:`~.quantize.QuantizeFrames` (the 256 levels a
  ``uint8`` holds), ``CatFrames(4)``; for training also ``EndOfLifeTransform``
  (life loss ends the value bootstrap) and ``SignTransform`` on the reward. Evaluation envs keep
  the raw reward and full episodes.
* ``minatar`` (:mod:`.minatar_games`): MinAtar's own gymnasium ids; the ``[10, 10, C]`` boolean
  grid becomes a ``[C, 10, 10]`` float image (``ToTensorImage(from_int=False)``).
* ``cliffwalk`` (:mod:`.cliffwalk`): the Blind Cliffwalk of ``env.n`` states; its one-hot
  observation is already float.

The image kinds say how the replay memory can keep their frames once, as ``uint8``
(``EnvKind.stored_frames``: the arguments of :class:`~torchrl_impper.replay.FrameStorage`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import torch
from omegaconf import DictConfig
from torch import nn
from torchrl.envs import (
    CatFrames,
    Compose,
    DoubleToFloat,
    EndOfLifeTransform,
    EnvBase,
    GrayScale,
    GymEnv,
    InitTracker,
    NoopResetEnv,
    Resize,
    RewardSum,
    SignTransform,
    StepCounter,
    ToTensorImage,
    Transform,
    TransformedEnv,
)

from torchrl_impper.envs.cliffwalk import register_blind_cliffwalk
from torchrl_impper.envs.minatar_games import register_minatar
from torchrl_impper.envs.networks import linear_q_network, minatar_q_network, mlp_q_network, nature_q_network
from torchrl_impper.envs.quantize import QuantizeFrames

PIXELS_KEY = "pixels"
OBSERVATION_KEY = "observation"
ATARI_STACK = 4  # frames per observation (CatFrames)


@dataclass(frozen=True)
class EnvKind:
    """Everything that depends on ``env.kind``: how its environments are built, what the networks
    read, how the memory keeps it. The trainers ask this record; nothing else branches on a kind.

    Attributes:
        gym_kwargs: called with the env config before ``GymEnv`` is built; registers the gymnasium
            ids the kind needs and returns the keyword arguments ``GymEnv`` (and through it
            ``gymnasium.make``) takes.
        transforms: called with the env config and ``train``; the kind's transforms, applied before
            the shared ``InitTracker``, ``RewardSum`` and ``StepCounter``.
        q_network: DQN's Q-network, ``q_network(env, observation_key, num_actions, hidden)``
            (:mod:`.networks`).
        observation_key: the key the networks read.
        done_key: the key that ends a value bootstrap where it is not the env's own ``done``
            (Atari's ``end-of-life``: a lost life); ``None``: the env's.
        stored_frames: for image observations, the ``FrameStorage`` arguments that keep each
            frame once as ``uint8`` (``key``, ``frames_per_stack``, ``scale``); ``None``: not images.
        no_vector_env: why ``collector.num_envs > 1`` (one gymnasium vector env) does not build for
            the kind, for the config check's message; ``None``: it builds.
    """

    gym_kwargs: Callable[[DictConfig], dict[str, Any]]
    transforms: Callable[[DictConfig, bool], list[Transform]]
    q_network: Callable[[EnvBase, str, int, list[int]], nn.Module]
    observation_key: str = OBSERVATION_KEY
    done_key: str | None = None
    stored_frames: dict[str, Any] | None = None
    no_vector_env: str | None = None


def _no_kwargs(cfg: DictConfig) -> dict[str, Any]:
    return {}


def _to_float(cfg: DictConfig, train: bool) -> list[Transform]:
    return [DoubleToFloat()]


def _atari_kwargs(cfg: DictConfig) -> dict[str, Any]:
    import ale_py

    gym.register_envs(ale_py)
    return {"frameskip": 1, "repeat_action_probability": 0.0, "frame_skip": cfg.frame_skip}


def _atari_transforms(cfg: DictConfig, train: bool) -> list[Transform]:
    transforms = [NoopResetEnv(noops=cfg.noop_max, random=True)]
    if train:
        transforms += [EndOfLifeTransform(), SignTransform(in_keys=["reward"])]
    return transforms + [
        ToTensorImage(in_keys=[PIXELS_KEY]),
        GrayScale(in_keys=[PIXELS_KEY]),
        Resize(84, 84, in_keys=[PIXELS_KEY]),
        QuantizeFrames(in_keys=[PIXELS_KEY]),
        CatFrames(N=ATARI_STACK, dim=-3, in_keys=[PIXELS_KEY]),
    ]


def _minatar_kwargs(cfg: DictConfig) -> dict[str, Any]:
    register_minatar()
    return {}


def _minatar_transforms(cfg: DictConfig, train: bool) -> list[Transform]:
    # [10, 10, C] bool -> [C, 10, 10] float32 (0/1, not divided by 255): what ConvNet reads
    return [ToTensorImage(in_keys=[OBSERVATION_KEY], from_int=False)]


def _cliffwalk_kwargs(cfg: DictConfig) -> dict[str, Any]:
    register_blind_cliffwalk()
    return {"n": cfg.n}


def _no_transforms(cfg: DictConfig, train: bool) -> list[Transform]:
    return []


ENV_MAKERS: dict[str, EnvKind] = {
    "classic": EnvKind(_no_kwargs, _to_float, mlp_q_network),
    "mujoco": EnvKind(_no_kwargs, _to_float, mlp_q_network),
    "atari": EnvKind(
        _atari_kwargs,
        _atari_transforms,
        nature_q_network,
        observation_key=PIXELS_KEY,
        done_key="end-of-life",  # EndOfLifeTransform's key
        stored_frames={"key": PIXELS_KEY, "frames_per_stack": ATARI_STACK, "scale": 255.0},
        no_vector_env="TorchRL's NoopResetEnv refuses a batched env, and the vector env's worker "
        "processes start without ale_py's gymnasium ids",
    ),
    "minatar": EnvKind(  # 0/1 grids: one frame, no scale
        _minatar_kwargs,
        _minatar_transforms,
        minatar_q_network,
        stored_frames={"key": OBSERVATION_KEY, "frames_per_stack": 1, "scale": 1.0},
        no_vector_env="the vector env's worker processes start without MinAtar's gymnasium ids",
    ),
    "cliffwalk": EnvKind(_cliffwalk_kwargs, _no_transforms, linear_q_network),
}


def env_kind(cfg: DictConfig) -> EnvKind:
    """The :class:`EnvKind` of ``cfg.kind``."""
    try:
        return ENV_MAKERS[cfg.kind]
    except KeyError:
        raise ValueError(f"env.kind={cfg.kind!r} is not one of {tuple(ENV_MAKERS)}") from None


def _gym_env(cfg: DictConfig, device: torch.device | str, **kwargs) -> GymEnv:
    kwargs.update(env_kind(cfg).gym_kwargs(cfg))
    if cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    try:
        return GymEnv(cfg.name, device=device, **kwargs)
    except (gym.error.NameNotFound, gym.error.NamespaceNotFound, gym.error.VersionNotFound) as err:
        raise ValueError(f"env.name={cfg.name!r} is not a registered gymnasium environment: {err}") from None


def make_env(
    cfg: DictConfig, *, seed: int, train: bool = True, device: torch.device | str = "cpu", num_envs: int = 1
) -> EnvBase:
    """Builds the training (``train=True``) or evaluation environment for ``cfg``, seeded;
    ``num_envs > 1`` steps that many copies as one gymnasium vector env (batch ``[num_envs]``)."""
    env = _gym_env(cfg, device, **({"num_envs": num_envs} if num_envs > 1 else {}))
    transforms = env_kind(cfg).transforms(cfg, train)
    env = TransformedEnv(env, Compose(*transforms, InitTracker(), RewardSum(), StepCounter()))
    env.set_seed(seed)
    return env
