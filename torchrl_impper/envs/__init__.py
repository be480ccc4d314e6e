"""Environments: gymnasium classic control, MuJoCo, Atari, MinAtar and the Blind Cliffwalk, built
as TorchRL envs with their transforms (:mod:`.make`: one :class:`EnvKind` per ``env.kind``).

* :func:`make_env`, :func:`env_kind`: what the trainers call (the kind's :class:`EnvKind` gives
  the observation key, the Q-network, the done key and how the memory keeps frames).
* :mod:`.networks`: the Q-network of each kind.
* :mod:`.quantize`: :class:`QuantizeFrames`, Atari frames rounded to the levels of one ``uint8``.
* :mod:`.minatar_games`: the five MinAtar games (Young & Tian 2019) through MinAtar's gymnasium ids.
* :mod:`.cliffwalk`: the Blind Cliffwalk (Schaul et al. 2016), registered with gymnasium as
  :data:`BLIND_CLIFFWALK_ID` when this package is imported, and the paper's memory of every
  transition (:func:`blind_cliffwalk_memory`) with its optimal values.
"""

from torchrl_impper.envs.cliffwalk import (
    BLIND_CLIFFWALK_ID,
    BlindCliffwalkEnv,
    blind_cliffwalk_memory,
    blind_cliffwalk_q_star,
    register_blind_cliffwalk,
    right_action,
)
from torchrl_impper.envs.make import ENV_MAKERS, EnvKind, env_kind, make_env
from torchrl_impper.envs.minatar_games import MINATAR_GAMES, register_minatar
from torchrl_impper.envs.quantize import QuantizeFrames

register_blind_cliffwalk()

__all__ = [
    "BLIND_CLIFFWALK_ID",
    "ENV_MAKERS",
    "MINATAR_GAMES",
    "BlindCliffwalkEnv",
    "EnvKind",
    "QuantizeFrames",
    "blind_cliffwalk_memory",
    "blind_cliffwalk_q_star",
    "env_kind",
    "make_env",
    "register_blind_cliffwalk",
    "register_minatar",
    "right_action",
]
