"""The Blind Cliffwalk (Schaul et al. 2016, "Prioritized Experience Replay", section 3.1, Fig. 1 and
appendix B.1), as a gymnasium environment and as the paper's memory of every transition.

Rules (:class:`BlindCliffwalkEnv`):

* states ``0 .. n-1`` in a chain; every episode starts in state 0;
* two actions, 0 and 1. In state ``s`` the "right" action is :func:`right_action` ``(s) = (s + 1) % 2``
  (1 in states 0, 2, 4, ...; 0 in states 1, 3, ...): the paper alternates which action is right
  from state to state, so that no generalisation over actions tells which one is right;
* the right action moves ``s -> s + 1`` with reward 0, except in the last state ``n - 1``, where it
  ends the episode (``terminated``) with reward 1, the only non-zero reward;
* the wrong action ends the episode (``terminated``) with reward 0 ("off the cliff");
* no time limit: an episode lasts at most ``n`` steps, so ``truncated`` is always false.

A uniformly random policy reaches the reward with probability ``2^-n`` per episode. The
observation is the one-hot vector of the state (``float32``, length ``n``), the representation
of the paper's tabular and linear Q (a linear layer on it, with its bias, is the paper's one-hot
features plus a constant bias feature, per action). An episode's last ``next`` observation (after
either ending) is the zero vector: there is no state after the episode, and ``terminated`` stops
the bootstrap.

The paper's memory (:func:`blind_cliffwalk_memory`) holds the transitions of all ``2^n`` action
sequences, each run until the episode ends: ``2^(n+1) - 2`` transitions, in the proportions a
random behaviour policy would meet them. In state ``k`` each action appears ``2^(n-1-k)``
times; the rewarding transition appears once. The optimal values (:func:`blind_cliffwalk_q_star`)
are ``Q*(k, right) = gamma^(n-1-k)`` and ``Q*(k, wrong) = 0``; the paper uses ``gamma = 1 - 1/n``
(appendix B.1).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict

BLIND_CLIFFWALK_ID = "torchrl_impper/BlindCliffwalk-v0"


def right_action(state: int | np.ndarray | torch.Tensor) -> Any:
    """The "right" action in ``state``: 1 in even states, 0 in odd ones (the paper alternates it)."""
    return (state + 1) % 2


def _check_n(n: int) -> None:
    if not isinstance(n, int | np.integer) or isinstance(n, bool) or n < 1:
        raise ValueError(f"Blind Cliffwalk: n={n!r} must be an integer >= 1 (env.n: states in the chain)")


class BlindCliffwalkEnv(gym.Env):
    """The Blind Cliffwalk with ``n`` states (module docstring: the rules)."""

    metadata = {"render_modes": []}

    def __init__(self, n: int = 10, render_mode: str | None = None) -> None:
        _check_n(n)
        self.n = int(n)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self.n,), dtype=np.float32)
        self.action_space = spaces.Discrete(2)
        self.state: int | None = None  # None once the episode has ended (envs/state.py saves it)

    def _observation(self, state: int | None) -> np.ndarray:
        obs = np.zeros(self.n, dtype=np.float32)
        if state is not None:
            obs[state] = 1.0
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)  # the dynamics are deterministic; this seeds self.np_random
        self.state = 0
        return self._observation(0), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.state is None:
            raise RuntimeError("BlindCliffwalkEnv.step after the episode ended: call reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"action={action!r} is not 0 or 1")
        state, right = self.state, int(action) == right_action(self.state)
        goal = right and state == self.n - 1
        self.state = state + 1 if right and not goal else None
        return self._observation(self.state), float(goal), self.state is None, False, {}


def register_blind_cliffwalk() -> None:
    """Registers :data:`BLIND_CLIFFWALK_ID` with gymnasium (once; ``import torchrl_impper.envs`` does it),
    so ``gymnasium.make(BLIND_CLIFFWALK_ID, n=...)`` and TorchRL's ``GymEnv(BLIND_CLIFFWALK_ID, n=...)``
    build it."""
    if BLIND_CLIFFWALK_ID not in gym.registry:
        gym.register(id=BLIND_CLIFFWALK_ID, entry_point=f"{__name__}:BlindCliffwalkEnv", kwargs={"n": 10})


def blind_cliffwalk_memory(n: int, *, seed: int | None = None) -> TensorDict:
    """The paper's replay memory: every transition of the ``2^n`` action sequences of length ``n``,
    each run in the environment until its episode ends (appendix B.1), ``2^(n+1) - 2`` in all.

    Sequence ``j`` takes the right action at step ``t`` when bit ``n-1-t`` of ``j`` is 1, so with
    ``seed=None`` the sequences come in that (lexicographic) order; with a seed, in a random order
    drawn from it (the paper's "in random order"). Each sequence's transitions stay together, in
    time order, like the episode that produced them.

    Returns:
        a TensorDict of batch size ``[2^(n+1) - 2]`` in TorchRL's transition layout, as
        ``GymEnv(BLIND_CLIFFWALK_ID, n=n)`` writes it (ready for ``replay_buffer.extend``):
        ``observation`` ``[N, n]`` float32 one-hot, ``action`` ``[N, 2]`` int64 one-hot, and
        ``next``: ``observation`` (zeros after the episode), ``reward`` ``[N, 1]`` float32,
        ``done``, ``terminated``, ``truncated`` ``[N, 1]`` bool.

    Example:
        >>> memory = blind_cliffwalk_memory(3)
        >>> memory.batch_size, int(memory["next", "reward"].sum()), int(memory["next", "done"].sum())
        (torch.Size([14]), 1, 8)
    """
    _check_n(n)
    sequences = torch.arange(2**n)
    if seed is not None:
        sequences = sequences[torch.randperm(2**n, generator=torch.Generator().manual_seed(seed))]
    steps = torch.arange(n)
    right = ((sequences[:, None] >> (n - 1 - steps)) & 1).bool()  # [2^n, n]: right action at step t
    # step t is taken when every earlier step was right; the state at step t is t
    taken = torch.cat([torch.ones(2**n, 1, dtype=torch.bool), right[:, :-1].cumprod(dim=1).bool()], dim=1)
    # row-major: sequence by sequence, each in time order
    state, right = steps.expand(2**n, n)[taken], right[taken]
    goal = right & (state == n - 1)
    terminated = ~right | goal
    action = torch.where(right, right_action(state), 1 - right_action(state))
    observation = torch.nn.functional.one_hot(state, n).float()
    next_observation = torch.nn.functional.one_hot((state + 1).clamp(max=n - 1), n).float()
    next_observation[terminated] = 0.0
    flag = terminated.unsqueeze(-1)
    return TensorDict(
        {
            "observation": observation,
            "action": torch.nn.functional.one_hot(action, 2),
            "next": {
                "observation": next_observation,
                "reward": goal.float().unsqueeze(-1),
                "done": flag.clone(),
                "terminated": flag.clone(),
                "truncated": torch.zeros_like(flag),
            },
        },
        batch_size=[len(state)],
    )


def blind_cliffwalk_q_star(n: int, gamma: float) -> torch.Tensor:
    """The optimal action values, ``[n, 2]`` indexed ``[state, action]``: ``gamma^(n-1-k)`` for the
    right action in state ``k`` (the reward 1 comes ``n - k`` steps later), 0 for the wrong one.

    Example:
        >>> blind_cliffwalk_q_star(3, 0.5)
        tensor([[0.0000, 0.2500],
                [0.5000, 0.0000],
                [0.0000, 1.0000]])
    """
    _check_n(n)
    if not 0 <= gamma <= 1:
        raise ValueError(f"gamma={gamma} must be in [0, 1]")
    states = torch.arange(n)
    q = torch.zeros(n, 2)
    q[states, right_action(states)] = torch.tensor(float(gamma)) ** (n - 1 - states).float()
    return q
