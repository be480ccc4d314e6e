"""Env steps/s of the trainers against Stable-Baselines3 and a plain PyTorch loop (issue #32).

A benchmark, not a test: nothing here gates CI. Everything runs in one process with
``torch.set_num_threads(1)``, learning every env step (one gradient step per env step), in steady
state. For each task (``--cases``) it builds, side by side:

* ``project_<scheme>`` for each ``--schemes`` value: this project's trainer through the code path
  ``impper-train`` runs (and ``project_<scheme>_guards_tensors`` beside it with ``--guards all
  tensors``: the same run at ``compile.guards=tensors``). The Hydra config is composed from
  ``torchrl_impper.train.CONFIG_DIR`` with the task's overrides, ``replay=<scheme>`` and the
  benchmark's own (no progress bar, no evaluation, no checkpoints; the preset's
  ``logger.every_frames``), plus ``--project-overrides``; ``Run(cfg, run_dir)`` is built from it
  and advanced batch by batch as ``Run.train()`` does: ``trainer.parts.collection.batches()`` (one
  iterator per trainer, kept across rounds) and ``trainer.iteration(data)`` per batch, inside
  TorchRL's ``timeit`` "collect" marks, minus the progress bar and the one-off wall-time estimate;
* ``sb3``: Stable-Baselines3's DDPG or DQN at the settings of the task's preset (the project's
  composed config before ``--project-overrides``, which change the project's runners only: network
  sizes, learning rates, Adam eps, gamma, tau, batch, buffer, learning starts, env steps per batch
  and updates per batch, target updates, exploration), advanced by
  ``model.learn(n, reset_num_timesteps=False)``;
* ``plain``: a CleanRL-style single-file loop written below (a numpy ring buffer, ``nn.Sequential``
  MLPs, default Adam with the same lr and eps, the gymnasium env directly): the floor a careful
  user gets with no framework.

Every runner first runs untimed past its learning starts (uniform-random actions fill the memory)
and ``--warmup-steps`` learning steps more, the project's last warm-up batch a logged one (a
``torch.compile`` of the project compiles here, the logged step's graph too; the trainers share
one compiled function, so dynamo's recompile limit is raised to let each keep its graphs), and
once all are warm, every runner takes ``SETTLE_BATCHES`` more untimed batches (a trainer built
later can make an earlier one recompile once). Then ``--rounds`` rounds of ``--steps`` env steps
each; every runner advances once per round, the order rotating from round to round, so a slow
spell of a shared machine hits all of them. The
report: per runner the median steps/s over rounds and its range, the gradient steps per env step
(a check that each runner learns every step), and per pair the median and range of the per-round
ratios (``project_<scheme>/sb3``, ``project_<scheme>/plain``, ``sb3/plain``). What the runners
cannot share is written down in :data:`MISMATCHES`, which goes into the results file. Imp-PER's
sweeps (every ``replay.refit_every`` gradient steps) are in the rounds only where the rounds span
one: the results count them (``sweeps_in_rounds``); on Walker2d (K = 1e4) the first, at the first
learning step, falls in the warm-up.

``--split`` times, after each runner's round, the round's gradient steps again with no env step
(``Runner.learn``: the project's ``Run.train_step``, SB3's ``model.train(gradient_steps=1)``, the
plain loop's ``update``), and reports each runner's learner microseconds per update and the rest
of its loop per env step (the round's time per step less the learner's time per update times the
updates per step), with the ratios of each part as for the steps/s. The extra gradient steps
change the learners' weights, not what is timed. SB3's DQN updates its target network in its
per-env-step callback, which ``train`` leaves out, so its learner time omits that copy (every
``target_update_every`` steps); its DDPG updates the targets inside ``train``.

The seeds fix each runner's initial weights and environment seeds; the runners interleave in one
process and SB3 and TorchRL draw from the global RNGs, so trajectories are not reproducible bit
for bit (the speeds do not depend on it).

``--replay`` runs the replay micro-benchmark instead: one training step's replay traffic, a sample
of B plus a priority update, at N = 1e5 and 1e6 items, B = 32 and 256, for

* ``torchrl_per``: ``TensorDictReplayBuffer(storage=LazyTensorStorage(N),
  sampler=PrioritizedSampler(N, alpha=0.6, beta=0.4))``: ``rb.sample(B)``, ``batch["td_error"] =
  priority``, ``rb.update_tensordict_priority(batch)``;
* ``impper``: ``make_replay_buffer("impper", N)`` (``ImpPERSampler``, ``TimestampWriter``), the same
  calls;
* ``impper_parts``: that buffer's sampler and storage called directly (``sampler.sample``,
  ``storage.get``, the info merged into the batch, ``sampler.update_priority``), to split the cost
  of the components from that of TorchRL's ``ReplayBuffer`` around them;
* ``tensor_tree``: TorchRL's buffer over ``TensorPrioritizedSampler(N, 0.6, 0.4, compile=True)``
  (the tensor sum tree, its draw and write compiled), the same calls as ``torchrl_per``;
* ``tensor_tree_parts``: that sampler and storage called directly, as ``impper_parts``;
* ``tensor_tree_eager``: the same sampler with ``compile=False``, called directly;
* ``tensor_tree_kernels``: the compiled sampler's two kernels alone on its tree's tensors (uniforms
  drawn, ``draw``, ``write_priorities``): what a fused step pays for the tree, without the
  sampler's checks and the storage's gather;
* ``tensor_tree_step``: one compiled ``write_then_draw`` a step on the same tree, the last batch's
  priorities written, the next batch drawn and its rows gathered from the CartPole columns (what
  cpprb's two calls do, in one compiled call);
* ``cpprb``: ``PrioritizedReplayBuffer(N, env_dict, alpha=0.6)``: ``sample(B, beta=0.4)``, then
  ``update_priorities(indexes, priorities)``;

all holding the same real CartPole transitions (random policy, tiled to N: observation 4 x
float32, action int64, reward float32, next observation, done bool) and the same random stored
priorities, timed in interleaved rounds of back-to-back blocks (``scripts/benchmarks/bench_sampler.py``'s
``interleave``): median microseconds per sample + update, and the median of per-round ratios to
cpprb.

    pip install -e ".[bench]" -c constraints.txt
    python scripts/benchmarks/bench_speed.py                                  # all three tasks, 5 rounds
    python scripts/benchmarks/bench_speed.py --cases cartpole_dqn --rounds 9 --out /tmp/cartpole.json
    python scripts/benchmarks/bench_speed.py --cases walker_ddpg_b32 --project-overrides compile.compile=true
    python scripts/benchmarks/bench_speed.py --replay                         # the replay micro-benchmark
    python scripts/benchmarks/bench_speed.py --rounds 2 --steps 200 --learning-starts 300 \\
        --out /tmp/smoke.json
"""

from __future__ import annotations

import argparse
import copy
import inspect
import itertools
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import cpprb
import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG, DQN
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from tensordict import TensorDict
from torch import nn
from torch.nn import functional as F
from torchrl import timeit
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.modules import OrnsteinUhlenbeckProcessModule

from torchrl_impper import TensorPrioritizedSampler, make_replay_buffer
from torchrl_impper.analysis import environment
from torchrl_impper.replay import tensor_sampler
from torchrl_impper.replay.sum_tree import compiled
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.config import GUARD_CHOICES
from torchrl_impper.trainers.run import Run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampler import buffer_step, interleave  # noqa: E402  (the replay timing)

ROOT = Path(__file__).resolve().parents[2]
SCHEMES = ("uniform", "per", "impper")
NEVER = 10**12  # an evaluation period no run reaches (in env steps)
SETTLE_BATCHES = 10  # untimed batches of every runner after all are warm (run_case)
EXTRA_PACKAGES = ("stable-baselines3", "cpprb", "mujoco")


@dataclass(frozen=True)
class Task:
    overrides: tuple[str, ...]  # impper-train overrides that make the task
    steps: int  # default env steps per round


TASKS = {
    "walker_ddpg_b32": Task(("experiment=paper_mujoco", "env=walker2d"), 1000),
    "walker_ddpg_b256": Task(("experiment=paper_mujoco", "env=walker2d", "replay.batch_size=256"), 1000),
    "cartpole_dqn": Task((), 2000),  # the default impper-train config
}

# TorchRL's exploration modules' defaults that the project's agents leave as they are: the plain loop
# reads them from the modules' signatures, so the three runners explore alike.
_OU = inspect.signature(OrnsteinUhlenbeckProcessModule).parameters
OU_DT, OU_EPS_INIT, OU_EPS_END = (_OU[name].default for name in ("dt", "eps_init", "eps_end"))

# What the SB3 and plain runners cannot match of the project's presets (written into the results).
MISMATCHES: dict[str, dict[str, dict[str, str]]] = {
    "sb3": {
        "common": {
            "replay": "SB3 samples its ReplayBuffer uniformly (no PER in SB3): its counterpart is "
            "project_uniform; project_per and project_impper pay for priorities SB3 does not have",
            "environment": "SB3 wraps the gymnasium env in Monitor + DummyVecEnv; the project in TorchRL's "
            "GymEnv with DoubleToFloat, InitTracker, RewardSum, StepCounter, stepped by FrameCollector "
            "(collector.kind=auto, the default) or by TorchRL's Collector (collector.kind=torchrl)",
            "global_rng": "SB3 seeds and draws from the global numpy/torch RNGs it shares with the project "
            "runners in this process",
        },
        "ddpg": {
            "grad_clip": "SB3's DDPG (TD3 with policy_delay=1) has no gradient clipping; the project clips "
            "the global norm of both networks' gradients at algo.grad_clip (5)",
            "noise_annealing": "none since issue #34: experiment=paper_mujoco sets algo.noise_frames=null "
            "(TorchRL's OU scale eps stays 1), as SB3's OrnsteinUhlenbeckActionNoise; results files "
            "from before annealed eps linearly 1 -> 0.1 over 1e6 env steps (1% less at 1e4 steps)",
            "update_order": "SB3 steps the critic, then the actor against the updated critic; the project "
            "backpropagates both losses of one batch in one summed backward and steps both optimizers",
            "observation_dtype": "SB3 stores Walker2d's float64 observations as float64 and casts them in "
            "the policy; the project stores float32 (DoubleToFloat)",
        },
        "dqn": {
            "double_dqn": "SB3's DQN bootstraps from max_a Q_target(s', a), not double DQN: one "
            "forward of the online network on s' fewer per gradient step",
            "loss": "SB3's DQN hard-codes the Huber loss (F.smooth_l1_loss); the project's preset is l2",
            "epsilon": "matched by replacing model.exploration_schedule with the project's linear "
            "schedule over env steps (SB3's own is a fraction of each learn() call's total_timesteps)",
            "target_update_interval": "SB3 counts env steps, the project gradient steps: the same period "
            "at one gradient step per env step",
        },
    },
    "plain": {
        "common": {
            "replay": "uniform sampling from a numpy ring buffer: its counterpart is project_uniform",
        },
        "ddpg": {
            "grad_clip": "clips each network's gradient norm at algo.grad_clip after its own backward; "
            "the project clips the global norm of both together",
            "update_order": "CleanRL's order: critic step, then the actor against the updated critic",
        },
        "dqn": {},
    },
}


# --------------------------------------------------------------------------- matched settings
@dataclass(frozen=True)
class Matched:
    """The settings every runner of a task shares, read from the project's composed config."""

    algo: str
    env_id: str
    hidden: tuple[int, ...]
    gamma: float
    lr: float  # DDPG: the critic's
    adam_eps: float
    grad_clip: float
    loss_function: str
    batch_size: int
    capacity: int
    learning_starts: int  # env steps of uniform-random actions; learning from the next one on
    frames_per_batch: int
    updates_per_batch: int
    actor_lr: float | None = None  # DDPG
    tau: float | None = None
    ou_theta: float | None = None
    ou_sigma: float | None = None
    noise_frames: int | None = None
    double_dqn: bool | None = None  # DQN
    target_update_every: int | None = None  # gradient steps
    eps_start: float | None = None
    eps_end: float | None = None
    eps_frames: int | None = None


def matched(cfg: Any) -> Matched:
    algo, col = cfg.algo, cfg.collector
    common = dict(
        algo=algo.name,
        env_id=cfg.env.name,
        hidden=tuple(algo.hidden),
        gamma=algo.gamma,
        lr=algo.lr,
        adam_eps=algo.adam_eps,
        grad_clip=algo.grad_clip,
        loss_function=algo.loss_function,
        batch_size=cfg.replay.batch_size,
        capacity=cfg.replay.capacity,
        learning_starts=col.init_random_frames,
        frames_per_batch=col.frames_per_batch,
        updates_per_batch=col.updates_per_batch,
    )
    if algo.name == "ddpg":
        return Matched(
            **common,
            actor_lr=algo.actor_lr,
            tau=algo.target_tau,
            ou_theta=algo.ou_theta,
            ou_sigma=algo.ou_sigma,
            noise_frames=algo.noise_frames,
        )
    if algo.name == "dqn":
        return Matched(
            **common,
            double_dqn=algo.double_dqn,
            target_update_every=algo.target_update_every,
            eps_start=algo.eps_start,
            eps_end=algo.eps_end,
            eps_frames=algo.eps_frames,
        )
    raise ValueError(f"algo={algo.name}: the benchmark has SB3 and plain runners for ddpg and dqn only")


def mismatches(s: Matched) -> dict[str, dict[str, str]]:
    """:data:`MISMATCHES` for ``s``'s algorithm, plus what this config adds to them."""
    found = {runner: {**by_algo["common"], **by_algo[s.algo]} for runner, by_algo in MISMATCHES.items()}
    if s.algo == "ddpg" and s.actor_lr != s.lr:
        found["sb3"]["actor_lr"] = f"SB3's DDPG takes one learning rate ({s.lr}); algo.actor_lr={s.actor_lr}"
    if s.algo == "dqn" and s.loss_function == "smooth_l1":
        del found["sb3"]["loss"]
    if s.updates_per_batch != s.frames_per_batch:
        raise ValueError(
            f"collector.updates_per_batch={s.updates_per_batch} != collector.frames_per_batch="
            f"{s.frames_per_batch}: the benchmark compares runners that learn once per env step"
        )
    return found


def compose_config(task: Task, overrides: list[str]) -> Any:
    return compose_job([*task.overrides, *overrides])


def benchmark_overrides(args: argparse.Namespace, total_frames: int | None = None) -> list[str]:
    """The overrides every project runner of a case gets (before ``--project-overrides``)."""
    overrides = [
        f"seed={args.seed}",
        "progress=false",
        f"eval.every_frames={NEVER}",
        "eval.stop_return=null",
        "checkpoint.every_frames=0",
    ]
    if args.learning_starts is not None:
        overrides.append(f"collector.init_random_frames={args.learning_starts}")
    if total_frames is not None:
        overrides.append(f"collector.total_frames={total_frames}")
    return overrides


# ------------------------------------------------------------------------------------- runners
class Runner(Protocol):
    steps: int  # env steps so far
    updates: int  # gradient steps so far

    def advance(self, steps: int) -> None: ...

    def warm_up(self, steps: int) -> None: ...

    def learn(self, updates: int) -> None: ...

    def close(self) -> None: ...


class ProjectRunner:
    """The project's trainer, advanced batch by batch as ``Run.train()`` does."""

    def __init__(self, cfg: Any, run_dir: Path) -> None:
        self.trainer = trainer = Run(cfg, run_dir)
        trainer.start_cadence()  # what train() sets before its loop, which iteration reads
        self.batches = trainer.parts.collection.batches()

    @property
    def steps(self) -> int:
        return self.trainer.counters.frames

    @property
    def updates(self) -> int:
        return self.trainer.counters.updates

    def advance(self, steps: int) -> None:
        trainer, end = self.trainer, self.steps + steps
        while trainer.counters.frames < end:
            timeit.mark_start("collect")
            data = next(self.batches)
            timeit.mark_end("collect")
            trainer.iteration(data)

    def warm_up(self, steps: int) -> None:
        """``advance(steps)``, its last batch a logged one: dynamo keeps one graph per value of
        ``loss.report_diagnostics`` (trainers/update.py), so both compile here, not in a round.
        The log cadence then goes on at multiples of ``logger.every_frames``, as in ``train()``."""
        trainer, fpb = self.trainer, self.trainer.cfg.collector.frames_per_batch
        self.advance(steps - fpb)
        trainer.log_at(trainer.counters.frames + fpb)
        self.advance(fpb)
        trainer.log_at()  # back on the cadence, as train() has it

    def learn(self, updates: int) -> None:
        """``updates`` gradient steps with no env step: ``Run.train_step``, what ``iteration``
        calls per update (the fused step, the target update, the replay schedule)."""
        for _ in range(updates):
            self.trainer.train_step()

    def close(self) -> None:
        self.trainer.close()


class SB3Runner:
    """Stable-Baselines3's DDPG or DQN at the settings ``s``; ``arguments`` are its constructor's."""

    def __init__(self, s: Matched, seed: int) -> None:
        env = gym.make(s.env_id)
        policy_kwargs = dict(net_arch=list(s.hidden), optimizer_kwargs=dict(eps=s.adam_eps))
        common = dict(
            learning_rate=s.lr,
            buffer_size=s.capacity,
            learning_starts=s.learning_starts,
            batch_size=s.batch_size,
            gamma=s.gamma,
            policy_kwargs=policy_kwargs,
            seed=seed,
            device="cpu",
            verbose=0,
        )
        if s.algo == "ddpg":
            dim = env.action_space.shape[-1]
            noise = OrnsteinUhlenbeckActionNoise(
                mean=np.zeros(dim), sigma=s.ou_sigma * np.ones(dim), theta=s.ou_theta, dt=OU_DT
            )
            arguments = dict(
                **common,
                tau=s.tau,
                train_freq=(s.frames_per_batch, "step"),
                gradient_steps=s.updates_per_batch,
                action_noise=noise,
            )
            self.model = DDPG("MlpPolicy", env, **arguments)
        else:
            arguments = dict(
                **common,
                train_freq=(s.frames_per_batch, "step"),
                gradient_steps=s.updates_per_batch,
                target_update_interval=s.target_update_every,  # env steps = gradient steps here
                max_grad_norm=s.grad_clip,
                exploration_initial_eps=s.eps_start,
                exploration_final_eps=s.eps_end,
            )
            self.model = model = DQN("MlpPolicy", env, **arguments)
            # the project's schedule over env steps (SB3's spans each learn() call's total)
            model.exploration_schedule = lambda _progress: epsilon(s, model.num_timesteps)
        self.arguments = {
            key: value if isinstance(value, int | float | str) else repr(value)
            for key, value in arguments.items()
        }

    @property
    def steps(self) -> int:
        return self.model.num_timesteps

    @property
    def updates(self) -> int:
        return self.model._n_updates

    def advance(self, steps: int) -> None:
        self.model.learn(total_timesteps=steps, reset_num_timesteps=False)

    warm_up = advance

    def learn(self, updates: int) -> None:
        """``updates`` gradient steps with no env step: ``model.train(gradient_steps=1)``, the call
        its ``learn`` makes after each env step here."""
        for _ in range(updates):
            self.model.train(gradient_steps=1, batch_size=self.model.batch_size)

    def close(self) -> None:
        self.model.get_env().close()


def epsilon(s: Matched, step: int) -> float:
    """DQN's exploration rate after ``step`` env steps (TorchRL's ``EGreedyModule`` schedule)."""
    return max(s.eps_end, s.eps_start - (s.eps_start - s.eps_end) * step / s.eps_frames)


def mlp(sizes: list[int], out: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers += [nn.Linear(a, b), nn.ReLU()] if i < len(sizes) - 2 else [nn.Linear(a, b)]
    return nn.Sequential(*layers, *([out] if out is not None else []))


class RingBuffer:
    """A numpy ring buffer of transitions; ``sample`` returns float32/int64 torch tensors."""

    def __init__(self, capacity: int, obs_dim: int, action_shape: tuple[int, ...], action_dtype: Any) -> None:
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, *action_shape), action_dtype)
        self.reward = np.zeros((capacity, 1), np.float32)
        self.terminated = np.zeros((capacity, 1), np.float32)
        self.capacity, self.cursor, self.size = capacity, 0, 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.cursor
        self.obs[i], self.action[i], self.reward[i] = obs, action, reward
        self.next_obs[i], self.terminated[i] = next_obs, terminated
        self.cursor, self.size = (i + 1) % self.capacity, min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> tuple[torch.Tensor, ...]:
        idx = rng.integers(0, self.size, batch_size)
        arrays = (self.obs, self.action, self.reward, self.next_obs, self.terminated)
        return tuple(torch.from_numpy(a[idx]) for a in arrays)


class PlainLoop:
    """The env loop the plain runners share: uniform-random actions for ``learning_starts`` steps,
    then ``act``; a transition stored every step; ``updates_per_batch`` gradient steps every
    ``frames_per_batch`` env steps once learning has started (``steps > learning_starts``)."""

    def __init__(self, s: Matched, seed: int) -> None:
        self.s, self.env = s, gym.make(s.env_id)
        self.rng = np.random.default_rng(seed)
        self.env.action_space.seed(seed)
        self.obs, _ = self.env.reset(seed=seed)
        self.steps = self.updates = 0
        torch.manual_seed(seed)

    def act(self) -> Any:
        raise NotImplementedError

    def on_episode_end(self) -> None:
        pass

    def update(self) -> None:
        raise NotImplementedError

    def advance(self, steps: int) -> None:
        s, env = self.s, self.env
        for _ in range(steps):
            action = env.action_space.sample() if self.steps < s.learning_starts else self.act()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            self.buffer.add(self.obs, action, reward, next_obs, terminated)
            self.obs = next_obs
            if terminated or truncated:
                self.obs, _ = env.reset()
                self.on_episode_end()
            self.steps += 1
            if self.steps > s.learning_starts and self.steps % s.frames_per_batch == 0:
                self.learn(s.updates_per_batch)

    warm_up = advance

    def learn(self, updates: int) -> None:
        for _ in range(updates):
            self.update()
            self.updates += 1

    def close(self) -> None:
        self.env.close()

    def td_loss(self, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return F.mse_loss(q, target) if self.s.loss_function == "l2" else F.smooth_l1_loss(q, target)


class PlainDDPG(PlainLoop):
    """CleanRL's DDPG (``ddpg_continuous_action.py``) with the project's OU noise and grad clip."""

    def __init__(self, s: Matched, seed: int) -> None:
        super().__init__(s, seed)
        space = self.env.action_space
        obs_dim, act_dim, hidden = self.env.observation_space.shape[0], space.shape[0], list(s.hidden)
        self.low, self.high = space.low, space.high
        self.scale = torch.tensor((space.high - space.low) / 2, dtype=torch.float32)
        self.bias = torch.tensor((space.high + space.low) / 2, dtype=torch.float32)
        self.actor = mlp([obs_dim, *hidden, act_dim], out=nn.Tanh())
        self.critic = mlp([obs_dim + act_dim, *hidden, 1])
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=s.actor_lr, eps=s.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=s.lr, eps=s.adam_eps)
        self.pairs = [
            (list(self.actor_target.parameters()), list(self.actor.parameters())),
            (list(self.critic_target.parameters()), list(self.critic.parameters())),
        ]
        self.buffer = RingBuffer(s.capacity, obs_dim, (act_dim,), np.float32)
        self.noise = np.zeros(act_dim)

    def act(self) -> np.ndarray:
        s = self.s
        with torch.no_grad():
            action = self.actor(torch.as_tensor(self.obs, dtype=torch.float32)) * self.scale + self.bias
        # TorchRL's OU process, its scale eps annealed over noise_frames env steps (None: never)
        self.noise += s.ou_theta * -self.noise * OU_DT + s.ou_sigma * math.sqrt(
            OU_DT
        ) * self.rng.standard_normal(self.noise.shape)
        eps = OU_EPS_INIT
        if s.noise_frames is not None:
            eps = max(OU_EPS_END, OU_EPS_INIT - (OU_EPS_INIT - OU_EPS_END) * self.steps / s.noise_frames)
        return np.clip(action.numpy() + eps * self.noise, self.low, self.high).astype(np.float32)

    def on_episode_end(self) -> None:
        self.noise[:] = 0

    def update(self) -> None:
        s = self.s
        obs, action, reward, next_obs, terminated = self.buffer.sample(self.rng, s.batch_size)
        with torch.no_grad():
            next_action = self.actor_target(next_obs) * self.scale + self.bias
            next_q = self.critic_target(torch.cat([next_obs, next_action], -1))
            target = reward + s.gamma * (1 - terminated) * next_q
        critic_loss = self.td_loss(self.critic(torch.cat([obs, action], -1)), target)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), s.grad_clip)
        self.critic_opt.step()
        actor_action = self.actor(obs) * self.scale + self.bias
        actor_loss = -self.critic(torch.cat([obs, actor_action], -1)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), s.grad_clip)
        self.actor_opt.step()
        with torch.no_grad():
            for target_params, params in self.pairs:
                for target_param, param in zip(target_params, params, strict=True):
                    target_param.lerp_(param, s.tau)


class PlainDQN(PlainLoop):
    """CleanRL's DQN (``dqn.py``) as double DQN, with the project's schedule and target period."""

    def __init__(self, s: Matched, seed: int) -> None:
        super().__init__(s, seed)
        obs_dim, n = self.env.observation_space.shape[0], int(self.env.action_space.n)
        self.q = mlp([obs_dim, *s.hidden, n])
        self.q_target = copy.deepcopy(self.q)
        self.optimizer = torch.optim.Adam(self.q.parameters(), lr=s.lr, eps=s.adam_eps)
        self.buffer = RingBuffer(s.capacity, obs_dim, (), np.int64)

    def act(self) -> int:
        if self.rng.random() < epsilon(self.s, self.steps):
            return int(self.env.action_space.sample())
        with torch.no_grad():
            return int(self.q(torch.as_tensor(self.obs, dtype=torch.float32)).argmax())

    def update(self) -> None:
        s = self.s
        obs, action, reward, next_obs, terminated = self.buffer.sample(self.rng, s.batch_size)
        with torch.no_grad():
            if s.double_dqn:
                next_action = self.q(next_obs).argmax(-1, keepdim=True)
                next_q = self.q_target(next_obs).gather(-1, next_action)
            else:
                next_q = self.q_target(next_obs).max(-1, keepdim=True).values
            target = reward + s.gamma * (1 - terminated) * next_q
        loss = self.td_loss(self.q(obs).gather(-1, action.unsqueeze(-1)), target)
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.q.parameters(), s.grad_clip)
        self.optimizer.step()
        if (self.updates + 1) % s.target_update_every == 0:
            self.q_target.load_state_dict(self.q.state_dict())


PLAIN = {"ddpg": PlainDDPG, "dqn": PlainDQN}


# ---------------------------------------------------------------------------------- measuring
def spread(values: list[float]) -> dict[str, Any]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "rounds": values}


def run_case(name: str, args: argparse.Namespace, run_root: Path) -> dict[str, Any]:
    task = TASKS[name]
    steps = args.steps or task.steps
    # the baselines match the preset; --project-overrides change only the project's runners
    base = compose_config(task, [f"replay={args.schemes[0]}", *benchmark_overrides(args)])
    s = matched(base)
    found = mismatches(s)
    if steps % s.frames_per_batch or args.warmup_steps % s.frames_per_batch:
        raise ValueError(
            f"{name}: --steps {steps} and --warmup-steps {args.warmup_steps} must be multiples of "
            f"collector.frames_per_batch={s.frames_per_batch}"
        )
    warmup = s.learning_starts + args.warmup_steps
    needed = warmup + (SETTLE_BATCHES + 10) * s.frames_per_batch + args.rounds * steps
    total = max(base.collector.total_frames, needed)  # the preset's, unless the benchmark runs longer
    overrides = [*benchmark_overrides(args, total), *args.project_overrides]
    runners: dict[str, Runner] = {}
    built = {}
    for scheme, guards in itertools.product(args.schemes, args.guards):
        label = f"project_{scheme}" + ("" if guards == "all" else f"_guards_{guards}")
        chosen = [f"replay={scheme}", *overrides, *([] if guards == "all" else [f"compile.guards={guards}"])]
        runners[label] = ProjectRunner(compose_config(task, chosen), run_root / f"{name}_{label}")
        built[label] = [*task.overrides, *chosen]
    runners["sb3"] = sb3 = SB3Runner(s, args.seed)
    runners["plain"] = PLAIN[s.algo](s, args.seed)
    if torch.get_num_threads() != 1:
        raise RuntimeError(
            f"torch uses {torch.get_num_threads()} threads after the runners were built, not 1"
        )
    print(f"{name}: warm-up, {warmup} env steps per runner ({s.learning_starts} random)", flush=True)
    warmup_seconds = {}
    for label, runner in runners.items():
        start = time.perf_counter()
        runner.warm_up(warmup)
        warmup_seconds[label] = time.perf_counter() - start
    # One more untimed pass now that every runner exists: a project trainer built after another can
    # fail a guard of the other's compiled graph (dynamo guards on process-wide state, e.g. the size
    # of tensordict's _TENSORCLASS_MEMO), which then recompiles here. A recompile that recurs still
    # lands in a round: TORCH_LOGS=recompiles names its guard.
    for runner in runners.values():
        runner.advance(SETTLE_BATCHES * s.frames_per_batch)
    at_rounds_start = {label: runner.updates for label, runner in runners.items()}
    rates: dict[str, list[float]] = {label: [] for label in runners}
    updates: dict[str, list[float]] = {label: [] for label in runners}
    learner_us: dict[str, list[float]] = {label: [] for label in runners}  # --split
    loads = []
    labels = list(runners)
    for r in range(args.rounds):
        shift = r % len(labels)
        for label in labels[shift:] + labels[:shift]:
            runner = runners[label]
            steps_before, updates_before = runner.steps, runner.updates
            start = time.perf_counter()
            runner.advance(steps)
            seconds = time.perf_counter() - start
            rates[label].append((runner.steps - steps_before) / seconds)
            updates[label].append((runner.updates - updates_before) / (runner.steps - steps_before))
            if args.split:  # the round's gradient steps again, alone
                made = runner.updates - updates_before
                start = time.perf_counter()
                runner.learn(made)
                learner_us[label].append((time.perf_counter() - start) / made * 1e6)
        loads.append(os.getloadavg())
        print(
            f"{name}: round {r + 1}/{args.rounds}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items())
        )
    ratios = {}
    pairs = [(label, base) for label in labels if label.startswith("project_") for base in ("sb3", "plain")]
    if {"project_impper", "project_per"} <= set(rates):  # Imp-PER's time a step over PER's
        pairs.append(("project_per", "project_impper"))
    for label, base in [*pairs, ("sb3", "plain")]:
        ratios[f"{label}/{base}"] = spread([a / b for a, b in zip(rates[label], rates[base], strict=True)])
    summary = {
        label: {
            "steps_per_s": spread(rates[label]),
            "updates_per_step": spread(updates[label]),
            "warmup_seconds": warmup_seconds[label],
            "steps": runner.steps,
            "updates": runner.updates,
        }
        for label, runner in runners.items()
    }
    if "project_impper" in runners:  # Imp-PER sweeps every K gradient steps: how many the rounds held
        k = runners["project_impper"].trainer.cfg.replay.refit_every
        done = runners["project_impper"].updates
        summary["project_impper"].update(
            refit_every=k, sweeps_in_rounds=done // k - at_rounds_start["project_impper"] // k
        )
    if args.split:
        rest_us = {
            label: [
                1e6 / rate - us * u
                for rate, us, u in zip(rates[label], learner_us[label], updates[label], strict=True)
            ]
            for label in runners
        }
        for label, row in summary.items():
            row.update(
                learner_us_per_update=spread(learner_us[label]), rest_us_per_step=spread(rest_us[label])
            )
        for label, base in [*pairs, ("sb3", "plain")]:  # times as fast as the baseline, as steps/s
            for part, times in (("learner", learner_us), ("rest", rest_us)):
                ours, theirs = times[label], times[base]
                ratios[f"{label}/{base} {part}"] = spread([b / a for a, b in zip(ours, theirs, strict=True)])
    for runner in runners.values():
        runner.close()
    return {
        "steps_per_round": steps,
        "warmup_steps": warmup,
        "settle_steps": SETTLE_BATCHES * s.frames_per_batch,
        "matched": asdict(s),
        "project_overrides": built,
        "sb3_arguments": sb3.arguments,
        "mismatches": found,
        "runners": summary,
        "ratios": ratios,
        "load_average_after_rounds": loads,
    }


def training_markdown(results: dict[str, Any]) -> str:
    lines = [
        "| task | runner | steps/s (median) | range | updates / env step (range) |",
        "|---|---|---:|---|---:|",
    ]
    for case, result in results["cases"].items():
        for label, row in result["runners"].items():
            rate, upd = row["steps_per_s"], row["updates_per_step"]
            lines.append(
                f"| {case} | {label} | {rate['median']:.0f} | {rate['min']:.0f}-{rate['max']:.0f} "
                f"| {upd['min']:.3f}-{upd['max']:.3f} |"
            )
    split = [
        (case, label, row) for case, r in results["cases"].items() for label, row in r["runners"].items()
    ]
    if any("learner_us_per_update" in row for _, _, row in split):
        lines += [
            "",
            "| task | runner | learner us / update (range) | rest of the loop us / env step (range) |",
        ]
        lines += ["|---|---|---:|---:|"]
        for case, label, row in split:
            a, b = row["learner_us_per_update"], row["rest_us_per_step"]
            lines.append(
                f"| {case} | {label} | {a['median']:.0f} ({a['min']:.0f}-{a['max']:.0f}) "
                f"| {b['median']:.0f} ({b['min']:.0f}-{b['max']:.0f}) |"
            )
    lines += ["", "| task | ratio | median | range |", "|---|---|---:|---|"]
    for case, result in results["cases"].items():
        for pair, row in result["ratios"].items():
            lines.append(f"| {case} | {pair} | {row['median']:.2f} | {row['min']:.2f}-{row['max']:.2f} |")
    env = results["environment"]
    lines += [
        "",
        f"{env['processor']}, {env['cores']} cores, commit {env['commit']}"
        f"{' (torchrl_impper/ modified)' if results['modified'] else ''}; load average at start "
        f"{' / '.join(f'{x:.2f}' for x in env['load_average'])}, at end "
        f"{' / '.join(f'{x:.2f}' for x in results['load_average_at_end'])}",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------- replay micro-benchmark
REPLAY_CANDIDATES = (
    "torchrl_per",
    "impper",
    "impper_parts",
    "tensor_tree",
    "tensor_tree_parts",
    "tensor_tree_eager",
    "tensor_tree_kernels",
    "tensor_tree_step",
    "cpprb",
)
ALPHA, BETA = 0.6, 0.4  # configs/replay/base.yaml's
REPLAY_NOTES = {
    "eps": "each memory keeps its own priority offset default: TorchRL's PrioritizedSampler and "
    "ImpPERSampler 1e-8, cpprb 1e-4",
    "items": "TorchRL's items: observation, action, next/{observation, reward, done} (Imp-PER's writer "
    "adds timestamp); cpprb's: obs, act, rew, next_obs, done; the same values",
    "batch": "the TorchRL buffers return a TensorDict of the batch, cpprb a dict of numpy arrays with "
    "weights and indexes",
}


def cartpole_arrays(count: int, seed: int) -> dict[str, np.ndarray]:
    """``count`` real CartPole-v1 transitions under a uniform-random policy, as numpy arrays."""
    env = gym.make("CartPole-v1")
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list] = {"obs": [], "act": [], "rew": [], "next_obs": [], "done": []}
    for _ in range(count):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for key, value in zip(rows, (obs, action, reward, next_obs, terminated), strict=True):
            rows[key].append(value)
        obs = env.reset()[0] if terminated or truncated else next_obs
    env.close()
    dtypes = {"obs": np.float32, "act": np.int64, "rew": np.float32, "next_obs": np.float32, "done": np.bool_}
    return {key: np.asarray(values, dtype=dtypes[key]) for key, values in rows.items()}


def replay_buffers(arrays: dict[str, np.ndarray], size: int, seed: int) -> dict[str, Any]:
    """The memories of ``size`` items, with the same data and the same stored priorities, and
    that data as plain columns (``columns``: obs, act, rew, next_obs, done) for the one-call step."""
    data = {key: value[np.arange(size) % len(value)] for key, value in arrays.items()}
    td = TensorDict(
        {
            "observation": torch.from_numpy(data["obs"]),
            "action": torch.from_numpy(data["act"]),
            "next": {
                "observation": torch.from_numpy(data["next_obs"]),
                "reward": torch.from_numpy(data["rew"]).unsqueeze(-1),
                "done": torch.from_numpy(data["done"]).unsqueeze(-1),
            },
        },
        batch_size=[size],
    )
    priorities = torch.rand(size, generator=torch.Generator().manual_seed(seed + 1))
    per = TensorDictReplayBuffer(
        storage=LazyTensorStorage(size),
        sampler=PrioritizedSampler(size, alpha=ALPHA, beta=BETA),
        batch_size=32,
        generator=torch.Generator().manual_seed(seed),
    )
    impper = make_replay_buffer(
        "impper", size, batch_size=32, alpha=ALPHA, beta=BETA, generator=torch.Generator().manual_seed(seed)
    )
    tensor_trees = {
        name: TensorDictReplayBuffer(
            storage=LazyTensorStorage(size),
            sampler=TensorPrioritizedSampler(size, ALPHA, BETA, compile=compiled),
            batch_size=32,
            generator=torch.Generator().manual_seed(seed),
        )
        for name, compiled in (("tensor_tree", True), ("tensor_tree_eager", False))
    }
    for rb in (per, impper, *tensor_trees.values()):
        rb.extend(td)
        rb.update_priority(torch.arange(size), priorities)
    env_dict = {
        "obs": {"shape": 4},
        "act": {"shape": 1, "dtype": np.int64},
        "rew": {},
        "next_obs": {"shape": 4},
        "done": {"dtype": np.bool_},
    }
    fast = cpprb.PrioritizedReplayBuffer(size, env_dict, alpha=ALPHA)
    fast.add(**data)
    fast.update_priorities(np.arange(size), priorities.numpy().astype(np.float64))
    columns = tuple(torch.from_numpy(data[key]) for key in ("obs", "act", "rew", "next_obs", "done"))
    return {"torchrl_per": per, "impper": impper, **tensor_trees, "columns": columns, "cpprb": fast}


def parts_step(rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor):
    """A buffer's own sampler and storage called directly, without TorchRL's ``ReplayBuffer``
    around them: what its sample + update costs apart from the buffer's Python path (locks,
    transforms, the info merge, ``update_tensordict_priority``'s reads)."""
    sampler, storage = rb.sampler, rb.storage

    def step() -> None:
        index, info = sampler.sample(storage, batch_size)
        batch = storage.get(index)
        batch.update(info)
        sampler.update_priority(index, priority)

    return step


def kernels_step(rb: TensorDictReplayBuffer, batch_size: int, priority: torch.Tensor):
    """The tensor tree's compiled draw and write on its tensors, nothing around them."""
    tree, draw, write = (
        rb.sampler.tree,
        compiled(tensor_sampler.draw),
        compiled(tensor_sampler.write_priorities),
    )
    value, beta = priority.to(tree.sums.dtype), torch.tensor(BETA, dtype=tree.sums.dtype)

    def step() -> None:
        uniform = torch.rand(batch_size, dtype=tree.sums.dtype)
        index, _ = draw(tree.sums, tree.mins, uniform, beta, tree.depth)
        write(tree.sums, tree.mins, index, value, 1e-8, ALPHA, tree.depth)  # eps: the sampler's

    return step


def one_call_step(rb: TensorDictReplayBuffer, columns: tuple[torch.Tensor, ...], batch_size: int, priority):
    """One compiled ``write_then_draw`` a step: the previous draw's priorities, the next draw and
    its rows of ``columns``."""
    tree, step = rb.sampler.tree, compiled(tensor_sampler.write_then_draw)
    value, beta = priority.to(tree.sums.dtype), torch.tensor(BETA, dtype=tree.sums.dtype)
    last = [torch.arange(batch_size)]

    def run() -> None:
        uniform = torch.rand(batch_size, dtype=tree.sums.dtype)
        last[0], _, _ = step(
            tree.sums, tree.mins, last[0], value, uniform, beta, 1e-8, ALPHA, tree.depth, columns
        )

    return run


def cpprb_step(rb: cpprb.PrioritizedReplayBuffer, batch_size: int, priority: torch.Tensor):
    values = priority.numpy().astype(np.float64)

    def step() -> None:
        batch = rb.sample(batch_size, beta=BETA)
        rb.update_priorities(batch["indexes"], values)

    return step


def run_replay(args: argparse.Namespace) -> list[dict[str, Any]]:
    arrays = cartpole_arrays(args.replay_transitions, args.seed)
    groups, keys = {}, {}
    for size in args.replay_sizes:
        buffers = replay_buffers(arrays, size, args.seed)
        for batch_size in args.replay_batches:
            priority = torch.rand(batch_size, generator=torch.Generator().manual_seed(args.seed + 2))
            name = f"N={size} B={batch_size}"
            groups[name] = {
                "torchrl_per": buffer_step(buffers["torchrl_per"], batch_size, priority),
                "impper": buffer_step(buffers["impper"], batch_size, priority),
                "impper_parts": parts_step(buffers["impper"], batch_size, priority),
                "tensor_tree": buffer_step(buffers["tensor_tree"], batch_size, priority),
                "tensor_tree_parts": parts_step(buffers["tensor_tree"], batch_size, priority),
                "tensor_tree_eager": parts_step(buffers["tensor_tree_eager"], batch_size, priority),
                "tensor_tree_kernels": kernels_step(buffers["tensor_tree"], batch_size, priority),
                "tensor_tree_step": one_call_step(
                    buffers["tensor_tree"], buffers["columns"], batch_size, priority
                ),
                "cpprb": cpprb_step(buffers["cpprb"], batch_size, priority),
            }
            keys[name] = {"N": size, "B": batch_size}
    timings = interleave(groups, args.rounds, args.replay_calls)
    rows = []
    for name, times in timings.items():
        row = {**keys[name]}
        for candidate in REPLAY_CANDIDATES:
            row[f"{candidate}_us"] = spread(times[candidate])
        for candidate in REPLAY_CANDIDATES[:-1]:
            ratios = [a / b for a, b in zip(times[candidate], times["cpprb"], strict=True)]
            row[f"{candidate}/cpprb"] = spread(ratios)
        rows.append(row)
    return rows


REPLAY_LABELS = {
    "torchrl_per": "TorchRL PER",
    "impper": "ImpPERSampler",
    "impper_parts": "its parts, no buffer",
    "tensor_tree": "tensor tree, compiled",
    "tensor_tree_parts": "its parts, no buffer",
    "tensor_tree_eager": "tensor tree, eager, parts",
    "tensor_tree_kernels": "tensor tree, kernels alone",
    "tensor_tree_step": "tensor tree, one call a step",
    "cpprb": "cpprb",
}


def replay_markdown(results: dict[str, Any]) -> str:
    """Microseconds per sample + update, then each candidate's ratio to cpprb: median (range)
    over rounds; the candidates a file holds (older files lack the tensor tree's)."""
    held = [c for c in REPLAY_CANDIDATES if any(f"{c}_us" in row for row in results["replay"])]
    compared = held[:-1]
    lines = [
        "| N | B | "
        + " | ".join(f"{REPLAY_LABELS[c]} (µs)" for c in held)
        + " | "
        + " | ".join(f"{REPLAY_LABELS[c]} / cpprb" for c in compared)
        + " |",
        "|---:|---:|" + "---:|" * len(held) + "---|" * len(compared),
    ]
    for row in results["replay"]:
        cells = [f"{row[f'{c}_us']['median']:.1f}" if f"{c}_us" in row else "" for c in held]
        for candidate in compared:
            ratio = row.get(f"{candidate}/cpprb")
            text = "" if ratio is None else f"{ratio['median']:.2f} ({ratio['min']:.2f}-{ratio['max']:.2f})"
            cells.append(text)
        lines.append(f"| {row['N']:.0e} | {row['B']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_markdown(paths: list[Path]) -> str:
    """One row per results file and project runner (with its ``--project-overrides``): the commit
    measured, its steps/s and the median (range) of its per-round ratios to SB3 and to the plain
    loop, measured in that file's process (each file one process: a project scheme beside SB3 and
    the plain loop)."""
    lines = [
        "| task | commit | runner | steps/s | SB3 | plain | runner / SB3 | runner / plain | load (1 min) |",
        "|---|---|---|---:|---:|---:|---|---|---|",
    ]
    replay_tables = []
    for path in paths:
        results = json.loads(path.read_text())
        if "replay" in results:  # a --replay file: its own table, after the training one
            replay_tables.append(f"{path.name}:\n\n{replay_markdown(results)}")
            continue
        commit = results["commit"][:7] + ("+" if results["modified"] else "")
        extra = " ".join(results["settings"]["project_overrides"])
        for case, result in results["cases"].items():
            runners, ratios = result["runners"], result["ratios"]
            loads = [load[0] for load in result["load_average_after_rounds"]]
            for label in (label for label in runners if label.startswith("project_")):
                cells = [f"{runners[name]['steps_per_s']['median']:.0f}" for name in (label, "sb3", "plain")]
                for base in ("sb3", "plain"):
                    r = ratios[f"{label}/{base}"]
                    cells.append(f"{r['median']:.2f} ({r['min']:.2f}-{r['max']:.2f})")
                load = f"{min(loads):.2f}-{max(loads):.2f}"
                runner = f"{label} {extra}".strip()
                lines.append(f"| {case} | {commit} | {runner} | " + " | ".join(cells) + f" | {load} |")
    return "\n\n".join(["\n".join(lines), *replay_tables])


# ------------------------------------------------------------------------------------------ main
def modified_paths() -> list[str]:
    """The package and config files that differ from the commit (the code measured is the tree's)."""
    status = subprocess.run(
        ["git", "-C", str(ROOT), "status", "--porcelain", "--", "torchrl_impper", "configs"],
        capture_output=True,
        text=True,
    ).stdout
    return [line[3:] for line in status.splitlines()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=list(SCHEMES))
    parser.add_argument(
        "--guards",
        nargs="+",
        default=["all"],
        choices=GUARD_CHOICES,
        help="compile.guards of the project's runners: one runner per scheme and value "
        "(project_<scheme> for all, project_<scheme>_guards_<value> otherwise)",
    )
    parser.add_argument("--rounds", type=int, default=None, help="rounds (default 5; --replay: 21)")
    parser.add_argument(
        "--steps", type=int, default=None, help="env steps per runner per round (walker 1000, cartpole 2000)"
    )
    parser.add_argument(
        "--warmup-steps", type=int, default=300, help="learning env steps after the fill, untimed"
    )
    parser.add_argument(
        "--learning-starts", type=int, default=None, help="every runner's random fill (default: the preset's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--project-overrides", nargs="*", default=[], help="extra Hydra overrides for the project runners"
    )
    parser.add_argument(
        "--split",
        action="store_true",
        help="after each runner's round, time its round's gradient steps again alone (Runner.learn): "
        "each runner's learner us per update and the rest of its loop per env step",
    )
    parser.add_argument("--replay", action="store_true", help="run the replay micro-benchmark instead")
    parser.add_argument(
        "--summarize", nargs="+", type=Path, default=None, help="results files: print a table, run nothing"
    )
    parser.add_argument("--replay-sizes", nargs="+", type=int, default=[100_000, 1_000_000])
    parser.add_argument("--replay-batches", nargs="+", type=int, default=[32, 256])
    parser.add_argument("--replay-calls", type=int, default=300, help="sample + update calls per timed block")
    parser.add_argument("--replay-transitions", type=int, default=4096, help="real transitions, tiled to N")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="default results/bench_speed/trainers.json (--replay: replay.json)",
    )
    args = parser.parse_args()
    if args.summarize:
        print(summary_markdown(args.summarize))
        return
    args.rounds = args.rounds or (21 if args.replay else 5)
    out = args.out or ROOT / "results" / "bench_speed" / ("replay.json" if args.replay else "trainers.json")

    torch.set_num_threads(1)
    # The project's trainers share GradientStep's code object, so dynamo keeps every trainer's graphs
    # (about 3 each) under one recompile limit (8): raised so that each compiles as it would alone.
    runners = len(args.schemes) * len(args.guards)
    torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 8 * runners)
    warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")  # rb.sample(B) is intended
    results: dict[str, Any] = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(*EXTRA_PACKAGES),
        "commit": subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip(),
        "modified": modified_paths(),
        "torch_threads": torch.get_num_threads(),
        "dynamo_recompile_limit": torch._dynamo.config.recompile_limit,
        "settings": {key: value for key, value in vars(args).items() if key != "out"},
    }
    started = time.perf_counter()
    if args.replay:
        results["replay_notes"] = REPLAY_NOTES
        results["replay"] = run_replay(args)
        table = replay_markdown(results)
    else:
        results["mismatches"] = MISMATCHES
        results["cases"] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for case in args.cases:
                results["cases"][case] = run_case(case, args, Path(tmp))
    results["load_average_at_end"] = os.getloadavg()
    results["wall_s"] = round(time.perf_counter() - started, 1)
    if not args.replay:
        table = training_markdown(results)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(table)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
