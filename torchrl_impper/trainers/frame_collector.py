"""``FrameCollector``: TorchRL's ``Collector`` batches for one gymnasium env with vector
observations, stepped frame by frame without TorchRL's per-frame TensorDict work.

TorchRL's ``Collector`` steps the env through ``EnvBase.step_and_maybe_reset``, its transforms and
the policy's ``TensorDictModule`` chain, and stacks one TensorDict per frame into the batch
(docs/benchmarks.md measures the trainers with each collector). This collector runs the same data
path with the TorchRL layers' arithmetic done once, in place:

* the gymnasium env is the one TorchRL's ``GymEnv`` built and seeded (``env.base_env``), stepped
  directly with the action (its index where one-hot, its array where bounded);
* the transforms of the ``classic`` and ``mujoco`` env kinds are their definitions on the carried
  step: ``DoubleToFloat`` (the observation in the spec's dtype), ``InitTracker`` (``is_init`` on
  the first step of an episode), ``RewardSum`` (``episode_reward``, summed in float32),
  ``StepCounter`` (``step_count``);
* the policy is TorchRL's exploration policy, called on a carried TensorDict of the observation,
  ``is_init`` and the policy's own state (the OU process's ``_ou_prev_noise`` and ``_ou_steps``),
  as the ``Collector`` calls it; or, faster, an :class:`Act`: the same policy as plain tensor code
  on one observation, with the same draws from torch's RNG in the same order (DQN's
  :class:`~torchrl_impper.trainers.dqn.EpsilonGreedyAct`, DDPG's
  :class:`~torchrl_impper.trainers.ddpg.OrnsteinUhlenbeckAct`);
* the frames are written into NumPy arrays and become one TensorDict per batch, with the keys,
  shapes and dtypes of TorchRL's batch (with an ``Act``, less the policy outputs it does not
  return: DQN's ``action_value`` and ``chosen_action_value``, which no loss reads and the
  trainers' storage drops).

With the same seed it gives TorchRL's batches value for value (``tests/unit/test_frame_collector.py``
runs both side by side), so a run is the same run either way: the first ``init_random_frames``
frames draw ``env.action_spec.rand()`` as ``env.rand_action`` does (and hold zeros for the
policy's outputs, as the ``Collector``'s preallocated batch does), and the policy is called once
on a fake step when the collector is built, as the ``Collector`` does to learn its output keys.
Its :meth:`state_dict` has the layout of ``Collector.state_dict`` (the transforms', ``frames``,
``iter``, ``traj_pool``), and :meth:`carried_state` the step carried to the next batch with the
policy's state, as ``EnvState`` checkpoints it.

What it refuses (:func:`unsupported`), with the reason, where TorchRL's ``Collector`` is the one
to use: a batched or vector env, a ``GymEnv`` with frame skip or an info reader, an observation
other than one ``"observation"`` tensor, an action neither one-hot nor bounded, and any
transform outside the four above (Atari's and MinAtar's stacks).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, OneHot
from torchrl.envs import Compose, DoubleToFloat, EnvBase, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import GymWrapper
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_impper._torchrl_compat import gymnasium_env, unchecked_tensordict

if TYPE_CHECKING:  # (fused_step imports the agents, which import this module)
    from torchrl_impper.trainers.fused_step import CompileClock


class Act(Protocol):
    """An exploration policy as plain tensor code on one frame: :class:`FrameCollector`'s faster
    path, called under ``torch.no_grad()`` in place of the TensorDict policy it equals."""

    discrete: bool  # True: it returns the action's index (a one-hot spec); False: the action (bounded)
    outputs: tuple[str, ...]  # the policy's outputs it returns beside the action (the batch keeps them)
    compile_clock: CompileClock | None  # its compile's seconds where it is compiled; None: eager

    def __call__(
        self, observation: torch.Tensor, state: TensorDictBase, first: bool
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The action for ``observation`` and the ``outputs``; ``state`` holds the policy's own
        carried entries (private keys, such as the OU process's), read and updated in place as the
        policy would; ``first``: the frame starts an episode (``is_init``)."""
        ...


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
    if not isinstance(env.action_spec, (OneHot, Bounded)):
        return f"it steps one-hot or bounded actions, not {type(env.action_spec).__name__}"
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
    """Batches of ``frames_per_batch`` frames of ``env`` under ``policy`` (module docstring), until
    ``total_frames``; the first ``init_random_frames`` frames take uniform actions.

    Args:
        env: a ``TransformedEnv`` over a TorchRL ``GymEnv`` with the ``classic`` or ``mujoco`` env
            kind's transforms (:func:`~torchrl_impper.envs.make_env`); refused with the reason
            otherwise.
        policy: the exploration policy, a TorchRL ``TensorDictModule``: called on the carried step
            (its observation, ``is_init`` and the policy's own state, such as the OU process's
            ``_ou_prev_noise``), as TorchRL's ``Collector`` calls it.
        frames_per_batch, total_frames, init_random_frames: as TorchRL's ``Collector`` takes them.

    Keyword Args:
        act: ``policy`` as an :class:`Act` (the same law and RNG draws), called instead of
            ``policy``: the faster path. The batch then holds the policy outputs it returns
            (``act.outputs``), not the others.
    """

    def __init__(
        self,
        env: EnvBase,
        policy: TensorDictModuleBase,
        *,
        frames_per_batch: int,
        total_frames: int,
        init_random_frames: int = 0,
        act: Act | None = None,
    ) -> None:
        reason = unsupported(env)
        if reason is not None:
            raise ValueError(f"FrameCollector cannot step this env: {reason}. Use TorchRL's Collector.")
        for name, value in (("frames_per_batch", frames_per_batch), ("total_frames", total_frames)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"FrameCollector: {name} must be a positive int, got {value!r}.")
        self._discrete = isinstance(env.action_spec, OneHot)
        if act is not None and act.discrete != self._discrete:
            gives = "an action's index" if act.discrete else "a continuous action"
            raise ValueError(
                f"FrameCollector: act ({type(act).__name__}) returns {gives}, and the env's actions are "
                f"{'discrete' if self._discrete else 'continuous'} ({type(env.action_spec).__name__}): "
                "give the act of the env's action kind, or act=None to call the policy."
            )
        self.env, self.policy, self.act = env, policy, act
        self.frames_per_batch, self.total_frames = frames_per_batch, total_frames
        self.init_random_frames = init_random_frames or 0
        self._gym = gymnasium_env(env)
        spec = env.observation_spec["observation"]
        self._obs_dtype, self._obs_shape = spec.dtype, tuple(spec.shape)
        self._action_spec = env.action_spec
        # the policy's outputs TorchRL's batch keeps (not its private state, not the action)
        self._outputs = (
            list(act.outputs)
            if act is not None
            else [k for k in policy.out_keys if k != "action" and not _private(k)]
        )
        self._carrier = TensorDict({}, batch_size=[])  # what the policy reads and keeps between frames
        self._frames = self._iter = 0
        self._next_traj = 0
        with torch.no_grad():
            self._start_episode(env.reset()["observation"])  # as Collector's first carrier
            fake = policy(env.fake_tensordict())  # Collector runs its policy once when built: the same draws
        # what a random frame holds for the policy's outputs: zeros, as in Collector's preallocated batch
        self._no_outputs = {key: torch.zeros_like(fake.get(key)) for key in self._outputs}

    # ------------------------------------------------------------------ the carried step
    def _start_episode(self, observation: torch.Tensor | np.ndarray) -> None:
        self._obs = torch.as_tensor(observation, dtype=self._obs_dtype)
        self._steps, self._return = 0, np.float32(0.0)
        self._traj, self._next_traj = self._next_traj, self._next_traj + 1

    def carried_state(self) -> tuple[TensorDictBase, dict[str, torch.Tensor]]:
        """The step carried to the next batch (with the policy's state) and the trajectory-id
        counter, as TorchRL's ``Collector`` holds them (``_carrier``, ``_traj_pool.state_dict()``)."""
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
                **{key: value.clone() for key, value in self._carrier.items() if _private(key)},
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
        self._carrier = TensorDict(
            {key: value.clone() for key, value in carrier.items() if _private(key)}, batch_size=[]
        )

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

    def _action(self, random: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The frame's action (an index where discrete) and the policy's extra outputs."""
        if random:
            action = self._action_spec.rand()  # env.rand_action's draw
            return (action.argmax(-1) if self._discrete else action), self._no_outputs
        carrier = self._carrier
        if self.act is not None:
            return self.act(self._obs, carrier, self._steps == 0)
        carrier.set("observation", self._obs)
        carrier.set("is_init", _FIRST if self._steps == 0 else _LATER)
        self.policy(carrier)
        action = carrier.get("action")
        return (action.argmax(-1) if self._discrete else action), {k: carrier.get(k) for k in self._outputs}

    def rollout(self) -> TensorDictBase:
        """One batch of ``frames_per_batch`` frames (the module docstring's keys)."""
        count = self.frames_per_batch
        obs = np.empty((count, *self._obs_shape), dtype=_numpy(self._obs_dtype))
        next_obs = np.empty_like(obs)
        actions: list[torch.Tensor] = []
        extras: dict[Any, list[torch.Tensor]] = {key: [] for key in self._outputs}
        steps, traj = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
        reward, before, after = (np.empty((count, 1), dtype=np.float32) for _ in range(3))
        terminated, truncated = np.empty((count, 1), dtype=bool), np.empty((count, 1), dtype=bool)
        random_frames = max(0, min(count, self.init_random_frames - self._frames))
        # as the Collector: its exploration type (RANDOM) whatever context the caller is in
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            for t in range(count):
                action, outputs = self._action(random=t < random_frames)
                actions.append(action)
                for key in self._outputs:
                    extras[key].append(outputs[key])
                obs[t], steps[t], traj[t] = self._obs.numpy(), self._steps, self._traj
                observation, r, term, trunc, _ = self._gym.step(
                    int(action) if self._discrete else action.numpy()
                )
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
        action = torch.stack(actions)
        if self._discrete:
            action = torch.nn.functional.one_hot(action, self._action_spec.space.n).to(
                self._action_spec.dtype
            )
        tree = self._batch(obs, next_obs, steps, traj, reward, before, after, terminated, truncated)
        tree["action"] = action
        tree.update({key: torch.stack(values) for key, values in extras.items()})
        return unchecked_tensordict(tree, torch.Size([count]))

    def _batch(self, obs, next_obs, steps, traj, reward, before, after, terminated, truncated) -> dict:
        """The frames' env entries as TorchRL's batch has them, a tree of tensors."""
        count = self.frames_per_batch
        steps = torch.from_numpy(steps).unsqueeze(-1)
        no = torch.zeros(count, 1, dtype=torch.bool)
        return {
            "observation": torch.from_numpy(obs),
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

    def shutdown(self) -> None:
        """Closes the env (as ``Collector.shutdown``)."""
        self.env.close()


_FIRST, _LATER = torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.bool)  # is_init


def _private(key: Any) -> bool:
    """TorchRL's private entries (a name starting with ``_``), which its collector leaves out of a batch."""
    return (key if isinstance(key, str) else key[-1]).startswith("_")


def _numpy(dtype: torch.dtype) -> np.dtype:
    return torch.empty((), dtype=dtype).numpy().dtype
