"""``FrameCollector``: TorchRL's ``Collector`` batches for one gymnasium env with vector
observations and discrete actions, stepped frame by frame at a small fraction of its cost.

TorchRL's ``Collector`` steps the env through ``EnvBase.step_and_maybe_reset``, its transforms and
the policy's ``TensorDictModule`` chain, and stacks one TensorDict per frame into the batch: on
CartPole about 1.3 ms a frame for a 13 us gymnasium step (docs/benchmarks.md measures it). This
collector runs the same data path with the TorchRL layers' arithmetic done once, in place:

* the gymnasium env is the one TorchRL's ``GymEnv`` built and seeded (``env.base_env``), stepped
  directly with the action's index;
* the transforms of the ``classic`` env kind are their definitions on the carried step:
  ``DoubleToFloat`` (the observation in the spec's dtype), ``InitTracker`` (``is_init`` on the
  first step of an episode), ``RewardSum`` (``episode_reward``, summed in float32),
  ``StepCounter`` (``step_count``);
* the policy is ``act``, a plain-tensor function of one observation that returns the action's
  index (:func:`~torchrl_impper.trainers.dqn.make_dqn_agent` builds it from the Q-network and the
  ``EGreedyModule``, with the same draws from torch's RNG in the same order);
* the frames are written into NumPy arrays and become one TensorDict per batch, with the keys,
  shapes and dtypes of TorchRL's batch, except the policy's extra outputs (DQN's
  ``action_value`` and ``chosen_action_value``, which no loss reads and the trainers' storage
  drops).

With the same seed it gives TorchRL's batches value for value (``tests/unit/test_frame_collector.py``
runs both side by side), so a run is the same run either way: the first ``init_random_frames``
frames draw uniform actions as ``env.rand_action`` does, and ``act`` is called once when the
collector is built, as TorchRL's ``Collector`` calls its policy once on a fake step to learn its
output keys (EGreedy's two draws, which the run's later draws follow). Its :meth:`state_dict`
has the layout of ``Collector.state_dict`` (the transforms', ``frames``, ``iter``, ``traj_pool``), and
:meth:`carried_state` the step carried to the next batch, as ``EnvState`` checkpoints it.

What it refuses (:func:`unsupported`), with the reason, where TorchRL's ``Collector`` is the one
to use: a batched or vector env, a ``GymEnv`` with frame skip or an info reader, an observation
other than one ``"observation"`` tensor, a non-one-hot action, and any transform outside the
four above (Atari's and MinAtar's stacks).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import OneHot
from torchrl.envs import Compose, DoubleToFloat, EnvBase, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import GymWrapper

from torchrl_impper._torchrl_compat import gymnasium_env, unchecked_tensordict

Act = Callable[[torch.Tensor], torch.Tensor]  # one observation -> the action's index (a 0-d tensor)
CARRIED = (InitTracker, RewardSum, StepCounter)  # the transforms the carried step does
TRANSFORMS = (DoubleToFloat, *CARRIED)  # DoubleToFloat: the observation cast to the spec's dtype


def unsupported(env: EnvBase) -> str | None:
    """Why :class:`FrameCollector` cannot step ``env`` (``None`` where it can)."""
    if not isinstance(env, TransformedEnv) or not isinstance(env.base_env, GymWrapper):
        return f"it steps a TorchRL GymEnv under a TransformedEnv, not {type(env).__name__}"
    base = env.base_env
    if base.batch_size != torch.Size([]):
        return f"it steps one env, and this one is batched {tuple(base.batch_size)}"
    if base.wrapper_frame_skip != 1 or base.info_dict_reader:
        return "it steps a GymEnv without frame skip or info readers"
    if not isinstance(env.action_spec, OneHot):
        return f"it steps one-hot (discrete) actions, not {type(env.action_spec).__name__}"
    transforms = list(env.transform) if isinstance(env.transform, Compose) else [env.transform]
    kinds = [type(t) for t in transforms]
    if (
        any(kind not in TRANSFORMS for kind in kinds)
        or not set(CARRIED) <= set(kinds)
        or len(set(kinds)) != len(kinds)
    ):
        names = ", ".join(t.__name__ for t in CARRIED)
        return f"it carries {names} (and DoubleToFloat), and the env has {[k.__name__ for k in kinds]}"
    observed = sorted(map(str, env.observation_spec.keys(True, True)))
    if observed != ["episode_reward", "is_init", "observation", "step_count"]:
        return (
            f"it reads one 'observation' tensor besides the transforms' keys, and the env observes {observed}"
        )
    for transform in transforms:
        if isinstance(transform, StepCounter) and transform.max_steps is not None:
            return "it carries a StepCounter without max_steps (the env's own time limit truncates)"
        if isinstance(transform, RewardSum) and list(transform.in_keys) != ["reward"]:
            return f"it sums 'reward' alone, and RewardSum reads {transform.in_keys}"
    return None


class FrameCollector:
    """Batches of ``frames_per_batch`` frames of ``env`` under ``act`` (module docstring), until
    ``total_frames``; the first ``init_random_frames`` frames take uniform actions.

    Args:
        env: a ``TransformedEnv`` over a TorchRL ``GymEnv``, as :func:`~torchrl_impper.envs.make_env`
            builds it for the ``classic`` kind; refused with the reason otherwise.
        act: the exploration policy, one observation to the action's index.
        frames_per_batch, total_frames, init_random_frames: as TorchRL's ``Collector`` takes them.
    """

    def __init__(
        self, env: EnvBase, act: Act, *, frames_per_batch: int, total_frames: int, init_random_frames: int = 0
    ) -> None:
        reason = unsupported(env)
        if reason is not None:
            raise ValueError(f"FrameCollector cannot step this env: {reason}. Use TorchRL's Collector.")
        for name, value in (("frames_per_batch", frames_per_batch), ("total_frames", total_frames)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"FrameCollector: {name} must be a positive int, got {value!r}.")
        self.env, self.act = env, act
        self.frames_per_batch, self.total_frames = frames_per_batch, total_frames
        self.init_random_frames = init_random_frames or 0
        self._gym = gymnasium_env(env)
        spec = env.observation_spec["observation"]
        self._obs_dtype, self._obs_shape = spec.dtype, tuple(spec.shape)
        self._actions = int(env.action_spec.space.n)
        self._action_dtype = env.action_spec.dtype
        self._frames = self._iter = 0
        self._next_traj = 0
        with torch.no_grad():
            self._start_episode(env.reset()["observation"])  # as Collector's first carrier
            act(self._obs)  # Collector runs its policy once when built (for its output keys): the same draws

    # ------------------------------------------------------------------ the carried step
    def _start_episode(self, observation: torch.Tensor | np.ndarray) -> None:
        self._obs = torch.as_tensor(observation, dtype=self._obs_dtype)
        self._steps, self._return = 0, np.float32(0.0)
        self._traj, self._next_traj = self._next_traj, self._next_traj + 1

    def carried_state(self) -> tuple[TensorDictBase, dict[str, torch.Tensor]]:
        """The step carried to the next batch and the trajectory-id counter, as TorchRL's
        ``Collector`` holds them (``_carrier``, ``_traj_pool.state_dict()``)."""
        carrier = TensorDict(
            {
                "observation": self._obs.clone(),
                "episode_reward": torch.tensor([self._return], dtype=torch.float32),
                "step_count": torch.tensor([self._steps], dtype=torch.int64),
                "is_init": torch.tensor([self._steps == 0]),
                "done": torch.zeros(1, dtype=torch.bool),
                "terminated": torch.zeros(1, dtype=torch.bool),
                "truncated": torch.zeros(1, dtype=torch.bool),
                ("collector", "traj_ids"): torch.tensor(self._traj),
            },
            batch_size=[],
        )
        return carrier, {"traj_id": torch.tensor(self._next_traj, dtype=torch.int32)}

    def load_carried_state(self, carrier: TensorDictBase, trajectories: dict[str, torch.Tensor]) -> None:
        """Puts back what :meth:`carried_state` (or TorchRL's ``Collector``) gave."""
        self._obs = carrier["observation"].to(self._obs_dtype).clone()
        self._return = np.float32(carrier["episode_reward"].reshape(-1)[0].item())
        self._steps = int(carrier["step_count"].reshape(-1)[0])
        self._traj = int(carrier["collector", "traj_ids"])
        self._next_traj = int(trajectories["traj_id"])

    def state_dict(self) -> dict[str, Any]:
        """``Collector.state_dict``'s layout: the transforms' state, frames, batches, next trajectory id."""
        return {
            "env_state_dict": self.env.transform.state_dict(),
            "frames": self._frames,
            "iter": self._iter,
            "traj_pool": {"traj_id": torch.tensor(self._next_traj, dtype=torch.int32)},
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """As ``Collector.load_state_dict``: the episode carried on is :class:`EnvState`'s to restore;
        without it the next frame starts a new trajectory id."""
        self.env.transform.load_state_dict(state_dict["env_state_dict"])
        self._frames, self._iter = int(state_dict["frames"]), int(state_dict["iter"])
        self._next_traj = int(state_dict["traj_pool"]["traj_id"])
        self._traj, self._next_traj = self._next_traj, self._next_traj + 1

    # ------------------------------------------------------------------ collection
    def __iter__(self) -> Iterator[TensorDictBase]:
        while self._frames < self.total_frames:
            yield self.rollout()

    def rollout(self) -> TensorDictBase:
        """One batch of ``frames_per_batch`` frames (the module docstring's keys)."""
        count = self.frames_per_batch
        obs = np.empty((count, *self._obs_shape), dtype=_numpy(self._obs_dtype))
        next_obs = np.empty_like(obs)
        action, steps, traj = (np.empty(count, dtype=np.int64) for _ in range(3))
        reward, before, after = (np.empty((count, 1), dtype=np.float32) for _ in range(3))
        terminated, truncated = np.empty((count, 1), dtype=bool), np.empty((count, 1), dtype=bool)
        random_frames = max(0, min(count, self.init_random_frames - self._frames))
        with torch.no_grad():
            for t in range(count):
                if t < random_frames:
                    index = int(torch.randint(self._actions, ()))  # env.rand_action's draw
                else:
                    index = int(self.act(self._obs))
                obs[t], action[t], steps[t], traj[t] = self._obs.numpy(), index, self._steps, self._traj
                observation, r, term, trunc, _ = self._gym.step(index)
                reward[t, 0], before[t, 0] = r, self._return
                after[t, 0] = before[t, 0] + reward[t, 0]  # RewardSum's float32 sum
                terminated[t, 0], truncated[t, 0] = term, trunc
                next_obs[t] = observation
                if term or trunc:
                    self._start_episode(self._gym.reset()[0])
                else:
                    self._obs = torch.from_numpy(next_obs[t].copy())
                    self._steps, self._return = self._steps + 1, after[t, 0]
        self._frames += count
        self._iter += 1
        return self._batch(obs, next_obs, action, steps, traj, reward, before, after, terminated, truncated)

    def _batch(
        self, obs, next_obs, action, steps, traj, reward, before, after, terminated, truncated
    ) -> TensorDict:
        """The frames as TorchRL's batch: built without TensorDict's per-entry checks (every
        tensor is made here with the batch's leading shape)."""
        count = self.frames_per_batch
        steps = torch.from_numpy(steps).unsqueeze(-1)
        no = torch.zeros(count, 1, dtype=torch.bool)
        tree = {
            "observation": torch.from_numpy(obs),
            "action": torch.nn.functional.one_hot(torch.from_numpy(action), self._actions).to(
                self._action_dtype
            ),
            "done": no,
            "terminated": no.clone(),
            "truncated": no.clone(),
            "is_init": steps == 0,
            "step_count": steps,
            "episode_reward": torch.from_numpy(before),
            "collector": {"traj_ids": torch.from_numpy(traj)},
            "next": {
                "observation": torch.from_numpy(next_obs),
                "reward": torch.from_numpy(reward),
                "done": torch.from_numpy(terminated | truncated),
                "terminated": torch.from_numpy(terminated),
                "truncated": torch.from_numpy(truncated),
                "is_init": no.clone(),
                "step_count": steps + 1,
                "episode_reward": torch.from_numpy(after),
            },
        }
        return unchecked_tensordict(tree, torch.Size([count]))

    def shutdown(self) -> None:
        """Closes the env (as ``Collector.shutdown``)."""
        self.env.close()


def _numpy(dtype: torch.dtype) -> np.dtype:
    return torch.empty((), dtype=dtype).numpy().dtype
