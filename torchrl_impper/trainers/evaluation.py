"""The greedy evaluation's episodes, streamed: each episode is stepped with TorchRL's env API
(``env.reset()``, ``policy(td)``, ``env.step(td)``, ``step_mdp``) and only the current step is
kept, so its memory does not grow with the episode's length.

``env.rollout(max_steps, policy, auto_cast_to_device=True)`` returns the same return
(``("next", "episode_reward")`` of its last step) but keeps every step: on Atari two 4x84x84
float stacks a step, gigabytes for one long episode (docs/training.md has the measured growth). Between two
steps a ``stopped`` callable is asked whether the run was told to stop (SIGTERM, SIGINT), so an
evaluation gives way within one step (:class:`EvaluationStopped`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp


class EvaluationStopped(Exception):
    """A stop arrived between two evaluation steps; the evaluation was left unfinished after
    ``episodes`` whole episodes and ``steps`` steps of the next one."""

    def __init__(self, steps: int, episodes: int = 0) -> None:
        super().__init__(f"{episodes} whole episodes and {steps} steps of the next")
        self.steps, self.episodes = steps, episodes


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: its return (``RewardSum``'s ``episode_reward`` at its last step)
    and the steps it took (at most the cap)."""

    reward: float
    steps: int


def greedy_episode(
    env: EnvBase,
    policy: TensorDictModuleBase,
    max_steps: int,
    device: torch.device,
    stopped: Callable[[], bool] = lambda: False,
) -> Episode:
    """Runs one episode of ``policy`` (on ``device``) in ``env`` from ``env.reset()`` until a done
    or ``max_steps`` steps, keeping only the current step; the return equals
    ``env.rollout(max_steps, policy, auto_cast_to_device=True)["next", "episode_reward"][-1]``.
    Raises :class:`EvaluationStopped` when ``stopped()`` is true before a step, and
    ``ValueError`` for a cap below one step (``rollout`` would return no step)."""
    if max_steps < 1:
        raise ValueError(f"an evaluation episode needs max_steps >= 1, got max_steps={max_steps}")
    td = env.reset()
    for step in range(1, max_steps + 1):
        if stopped():
            raise EvaluationStopped(step - 1)
        td = td.to(device)
        td.update(policy(td))
        td = env.step(td.to(env.device))
        if step == max_steps or bool(td["next", "done"].any()):
            break
        td = step_mdp(td, exclude_action=False)
    return Episode(float(td["next", "episode_reward"].reshape(-1)[-1]), step)
