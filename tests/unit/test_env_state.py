"""An environment saved as data continues exactly (issue #50): for each env kind the project ships,
an env stepped part way, saved through TorchRL's checkpoint (JSON and memmaps, no pickle) and put
back into a fresh env built with another seed, then steps, resets and draws exactly as the
original does, bit for bit, over several episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from torchrl.checkpoint import Checkpoint

from torchrl_impper.envs import BLIND_CLIFFWALK_ID, MINATAR_GAMES, register_minatar
from torchrl_impper.envs.state import env_state, load_env_state
from torchrl_impper.trainers.data_files import pickle_problem

# the kwargs TorchRL's GymEnv builds each with (envs/make.py), without gymnasium's env checker,
# which GymEnv does not add either; every episode cut at EPISODE steps (env.max_episode_steps), so
# that each env resets a few times after the save
ENVS = {
    "CartPole-v1": {},
    "Acrobot-v1": {},
    "MountainCar-v0": {},
    "Hopper-v5": {},
    "InvertedPendulum-v5": {},
    BLIND_CLIFFWALK_ID: {"n": 5},
    **{game_id: {} for game_id in MINATAR_GAMES.values()},
    "ALE/Pong-v5": {"frameskip": 1, "repeat_action_probability": 0.0},
}
BEFORE, AFTER, EPISODE = 300, 300, 120  # steps before the save, then after it; the time limit


def make(env_id: str) -> gym.Env:
    if env_id.startswith("ALE/"):
        import ale_py

        gym.register_envs(ale_py)
    register_minatar()
    return gym.make(env_id, disable_env_checker=True, max_episode_steps=EPISODE, **ENVS[env_id])


class Saved:
    """A checkpoint component holding an env's data state (what ``EnvState`` holds of it)."""

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    def state_dict(self) -> dict:
        state, unsaved = env_state(self.env)
        assert unsaved is None, unsaved
        return {"layers": state}

    def load_state_dict(self, state: dict) -> None:
        load_env_state(self.env, state["layers"])


def step(env: gym.Env, action) -> tuple:
    """One step, and the next episode's first observation where it ended."""
    obs, reward, terminated, truncated, _ = env.step(action)
    first = env.reset()[0] if terminated or truncated else None
    return obs, reward, terminated, truncated, first


@pytest.mark.parametrize("env_id", list(ENVS))
def test_an_env_saved_as_data_continues_exactly(env_id, tmp_path):
    original = make(env_id)
    original.reset(seed=0)
    original.action_space.seed(1)
    actions = [original.action_space.sample() for _ in range(BEFORE + AFTER)]
    for action in actions[:BEFORE]:
        step(original, action)
    Checkpoint(env=Saved(original)).save(tmp_path / "checkpoint")
    assert pickle_problem(tmp_path / "checkpoint") is None  # JSON and memmaps only
    restored = make(env_id)
    restored.reset(seed=99)  # another episode, another generator state: all of it is overwritten
    Checkpoint(env=Saved(restored)).load(tmp_path / "checkpoint")
    episodes = 0
    for action in actions[BEFORE:]:
        want, got = step(original, action), step(restored, action)
        for a, b in zip(want, got, strict=True):
            assert (a is None and b is None) or np.array_equal(a, b)
        episodes += want[-1] is not None
    assert episodes >= AFTER // EPISODE  # resets (np_random) were compared too


def test_an_env_without_a_data_state_says_which_layer():
    vector = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    assert env_state(vector) == (
        None,
        "gymnasium.vector.sync_vector_env.SyncVectorEnv has no data state (envs/state.py:LAYER_STATES)",
    )


def test_a_state_of_another_env_is_refused_naming_both():
    state, _ = env_state(make("CartPole-v1"))
    with pytest.raises(
        ValueError, match=r"the checkpoint's environment is \[.*CartPoleEnv'\], this run's is "
    ):
        load_env_state(make("Acrobot-v1"), state)
