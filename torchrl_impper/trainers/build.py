"""Builds the parts of an off-policy run from the config; :mod:`.run` runs them.

::

    cfg.env                              -> training and evaluation environments (envs/make.py)
    cfg.algo, cfg.replay.loss            -> Agent (dqn.py, ddpg.py, td3.py, sac.py): networks,
                                            exploration, the TorchRL loss wrapped in the
                                            scheme's correction
    cfg.replay.storage/sampler/writer    -> TensorDictReplayBuffer, here or in a Ray actor; image
                                            envs' frames go to a FrameStorage (replay.memory)
    cfg.replay.schedule                  -> the per-step schedule, given the buffer and loss.td_error
    cfg.replay.beta_end                  -> TorchRL's LinearScheduler on the sampler's beta (if any)
    cfg.compile                          -> the learner's gradient step, eager or compiled (update.py)
    cfg.replay.tree                      -> TorchRL's C++ sum trees, or a tensor tree drawn and
                                            written inside the compiled step (fused_replay.py)
    cfg.collector                        -> TorchRL Collector, here or on Ray workers, or the
                                            FrameCollector (frame_collector.py)

The replay nodes are ``_target_`` configs (``configs/replay/<scheme>.yaml``) built by
:mod:`torchrl_impper.schemes`, the route ``make_replay_buffer`` takes too: nothing here knows
which scheme it builds. ``replay.backend`` and
``collector.backend`` pick a builder from :data:`REPLAY_BUILDERS` and :data:`COLLECTOR_BUILDERS`,
so the Ray mode is another way to build the same parts and the loop never asks which mode runs.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from functools import partial
from typing import Any

import torch
from hydra.utils import get_object
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.scheduler import LinearScheduler
from torchrl.envs import EnvBase, MultiStepTransform

from torchrl_impper.config_nodes import constructor_signature
from torchrl_impper.distributed.collector import collect, make_ray_collector
from torchrl_impper.distributed.replay import RemoteReplayBuffer, ReplayService
from torchrl_impper.distributed.runtime import ray_init_config
from torchrl_impper.envs import env_kind, make_env
from torchrl_impper.replay.frames import FrameStorage
from torchrl_impper.replay.laber import LaBERSchedule
from torchrl_impper.schemes import buffer_components, build_component, build_schedule
from torchrl_impper.trainers.agent import Agent
from torchrl_impper.trainers.checkpoints import EnvState
from torchrl_impper.trainers.ddpg import make_ddpg_agent
from torchrl_impper.trainers.dqn import make_dqn_agent
from torchrl_impper.trainers.frame_collector import FrameCollector, unsupported
from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.fused_step import FusedStep, fusable
from torchrl_impper.trainers.parts import Collection, Parts
from torchrl_impper.trainers.sac import make_sac_agent
from torchrl_impper.trainers.td3 import make_td3_agent
from torchrl_impper.trainers.update import learner_step

AGENTS = {"dqn": make_dqn_agent, "ddpg": make_ddpg_agent, "td3": make_td3_agent, "sac": make_sac_agent}


def build(cfg: DictConfig) -> Parts:
    """Every part of a run, in a fixed order (the global RNG is seeded first, so the networks'
    initial weights depend on ``seed`` only)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.num_threads)
    device = torch.device(cfg.device)
    rc = cfg.replay
    env = make_env(cfg.env, seed=cfg.seed, num_envs=cfg.collector.num_envs)
    eval_env = make_env(cfg.env, seed=cfg.seed + cfg.eval.env_seed_offset, train=False)
    agent = AGENTS[cfg.algo.name](cfg, env, build_component(rc, "loss"))
    agent.loss.to(device)
    reason = tensor_tree_refusal(cfg, agent)
    if rc.tree == "tensor" and reason is not None:
        raise ValueError(f"replay.tree=tensor: {reason}; use replay.tree=auto or torchrl")
    on_tensor_tree = rc.tree != "torchrl" and reason is None
    replay_cfg = with_tensor_tree(cfg) if on_tensor_tree else cfg
    replay, shutdown = REPLAY_BUILDERS[rc.backend](replay_cfg, agent.loss.loss_module.tensor_keys.done)
    schedule = build_schedule(rc, replay, agent.loss.td_error)
    beta_scheduler = None
    if hasattr(replay.sampler, "beta"):
        col = cfg.collector
        learning_batches = max(1, (col.total_frames - col.init_random_frames) // col.frames_per_batch)
        beta_scheduler = LinearScheduler(
            replay.sampler,
            "beta",
            final_value=rc.beta_end,
            num_steps=learning_batches * col.updates_per_batch,
        )
    collection = COLLECTOR_BUILDERS[cfg.collector.backend](cfg, env, agent, replay, device)
    update: Any = learner_step(
        agent, compile=cfg.compile.compile, mode=cfg.compile.compile_mode, guards=cfg.compile.guards
    )
    if on_tensor_tree:  # the draw and the priority write inside the step's graph
        update = FusedReplayStep(replay, update)
    if isinstance(schedule, LaBERSchedule) and isinstance(update, FusedStep) and update.compiled:
        schedule.use_td_error(update.td_error)  # the draw's forward pass every step, compiled too
    return Parts(device, env, eval_env, agent, update, replay, schedule, beta_scheduler, collection, shutdown)


# ----------------------------------------------------------------------------- replay builders
def _buffer_arguments(cfg: DictConfig, done_key: Any) -> dict[str, Any]:
    """Storage, sampler and writer as constructors (the buffer calls them), the batch size, and
    the n-step transform when ``replay.n_steps > 1`` (:func:`n_step_transform`).

    With ``replay.memory=frames`` (the default) an env kind with image observations
    (``EnvKind.stored_frames``) gets a :class:`~torchrl_impper.replay.FrameStorage` of
    ``replay.capacity`` slots in place of ``replay.storage``: each frame once, as ``uint8``,
    the stacks rebuilt on every read."""
    rc = cfg.replay
    arguments = buffer_components(rc)
    frames = env_kind(cfg.env).stored_frames
    if rc.memory == "frames" and frames is not None:
        arguments["storage"] = partial(
            FrameStorage, rc.capacity, num_envs=cfg.collector.num_envs, n_steps=rc.n_steps, **frames
        )
    if rc.n_steps > 1:
        arguments["transform"] = n_step_transform(rc.n_steps, cfg.algo.gamma, done_key)
    return {**arguments, "batch_size": rc.batch_size}


def n_step_transform(n_steps: int, gamma: float, done_key: Any) -> MultiStepTransform:
    """TorchRL's ``MultiStepTransform``, set so that no target bootstraps past an episode's end.

    The memory then stores, for the item at step :math:`t` whose window ends at
    :math:`t+k-1` (:math:`k \\le n`, cut at the first ``done_key`` in it), the reward sum
    :math:`R_t = \\sum_{i<k} \\gamma^i r_{t+i}`, ``next`` from step :math:`t+k-1`
    (:math:`s_{t+k}`) and ``steps_to_next_obs`` :math:`= k`, which the learner's and the sweep's
    value estimators read alike: :math:`y_t = R_t + \\gamma^k (1 - \\text{terminated}_{t+k-1})
    \\max_a Q'(s_{t+k}, a)` for DQN, and so on.

    * ``done_keys=[]``: TorchRL's default leaves the done flags at step :math:`t`'s own, so a
      window that ends at a termination stored ``terminated=False`` and bootstrapped from the
      terminal observation (TorchRL 0.14.1 and 0.15.0, docs/api.md "Upstream defects"). With no
      key exempt, every ``next`` entry, the flags included, is taken from step :math:`t+k-1`:
      a window ending at a termination does not bootstrap, one ending at a truncation does.
    * ``done_key``: the loss's own done key cuts the window, so a lost life ends the reward sum
      where the loss ends the bootstrap (``end-of-life`` on Atari, which TorchRL's
      ``EndOfLifeTransform`` also sets at every episode end).
    """
    return MultiStepTransform(n_steps=n_steps, gamma=gamma, done_key=done_key, done_keys=[])


def local_replay(cfg: DictConfig, done_key: Any) -> tuple[TensorDictReplayBuffer, list[Callable[[], None]]]:
    generator = torch.Generator().manual_seed(cfg.seed)
    return TensorDictReplayBuffer(**_buffer_arguments(cfg, done_key), generator=generator), []


def ray_replay(cfg: DictConfig, done_key: Any) -> tuple[RemoteReplayBuffer, list[Callable[[], None]]]:
    """The memory in a TorchRL ``RayReplayBuffer`` actor (:mod:`torchrl_impper.distributed.replay`)."""
    arguments = _buffer_arguments(cfg, done_key)
    service = ReplayService(
        **arguments,
        generator=torch.Generator().manual_seed(cfg.seed),
        service_backend="ray",
        service_backend_options={
            "ray_init_config": ray_init_config(cfg.ray),
            "remote_config": {"num_cpus": cfg.ray.buffer_cpus},
        },
    )
    replay = RemoteReplayBuffer(service, make_local=partial(TensorDictReplayBuffer, **arguments))
    return replay, [replay.shutdown]


REPLAY_BUILDERS = {"local": local_replay, "ray": ray_replay}


# the samplers that have a tensor-tree form, by their config _target_: replay.tree=auto puts them
# on it where the step is one graph
TENSOR_TREE_SAMPLERS = {
    "torchrl_impper.CheckedPrioritizedSampler": "torchrl_impper.TensorPrioritizedSampler",
    "torchrl_impper.ImpPERSampler": "torchrl_impper.TensorImpPERSampler",
}


def tensor_tree_refusal(cfg: DictConfig, agent: Agent) -> str | None:
    """Why this run's replay cannot be drawn and written inside the learner's compiled step
    (:class:`~.fused_replay.FusedReplayStep` on the sampler's tensor-tree form,
    :data:`TENSOR_TREE_SAMPLERS`), ``None`` where it can."""
    rc = cfg.replay
    target = rc.sampler.get("_target_")
    if target not in TENSOR_TREE_SAMPLERS:
        return f"replay={rc.name}'s sampler ({target}) has no tensor-tree form"
    # an argument the tensor form does not take is fine at the value it implements: the default
    takes = constructor_signature(get_object(TENSOR_TREE_SAMPLERS[target])).parameters
    default = {name: p.default for name, p in constructor_signature(get_object(target)).parameters.items()}
    extra = sorted(
        f"{key}={rc.sampler[key]!r}"
        for key in rc.sampler
        if key not in takes and not key.startswith("_") and rc.sampler[key] != default.get(key, object())
    )
    if extra:
        return f"replay.sampler sets {', '.join(extra)}, which {TENSOR_TREE_SAMPLERS[target]} does not take"
    if not cfg.compile.compile:
        return "the tree is drawn and written inside the compiled step, and compile.compile=false"
    if not fusable(agent.optimizer):
        return f"algo={cfg.algo.name}'s step is not one graph (its optimiser runs eager: trainers/update.py)"
    if torch.device(cfg.device).type != "cpu":
        return f"the memory is on the CPU and the learner on device={cfg.device}"
    if rc.backend != "local":
        return f"replay.backend={rc.backend} keeps the memory in another process"
    if rc.n_steps > 1:
        return f"replay.n_steps={rc.n_steps} puts a transform on the buffer, which the step would skip"
    if rc.memory == "frames" and env_kind(cfg.env).stored_frames is not None:
        return f"env={cfg.env.name}'s frames are rebuilt into stacks on every read (replay.memory=frames)"
    return None


def with_tensor_tree(cfg: DictConfig) -> DictConfig:
    """``cfg`` with the sampler node on its tensor-tree form (its kernels compiled, for the
    writes of new items outside the step)."""
    cfg = copy.deepcopy(cfg)
    node = OmegaConf.to_container(cfg.replay.sampler, resolve=False)  # interpolations kept
    assert isinstance(node, dict)
    target = TENSOR_TREE_SAMPLERS[node["_target_"]]
    takes = constructor_signature(get_object(target)).parameters
    # an argument it does not take is at its default (tensor_tree_refusal): what it implements
    node = {key: value for key, value in node.items() if key in takes or str(key).startswith("_")}
    with open_dict(cfg):
        cfg.replay.sampler = OmegaConf.create({**node, "_target_": target, "compile": True})
    return cfg


# ----------------------------------------------------------------------------- collector builders
def local_collection(
    cfg: DictConfig, env: EnvBase, agent: Agent, replay: Any, device: torch.device
) -> Collection:
    """TorchRL's ``Collector``, or :class:`~.frame_collector.FrameCollector` where
    ``collector.kind`` asks for it and the run allows it (``auto``: wherever it does)."""
    col = cfg.collector
    reason = frame_collector_refusal(cfg, env)
    if col.kind == "frames" and reason is not None:
        raise ValueError(f"collector.kind=frames: {reason}; use collector.kind=auto or torchrl")
    frames = {
        "frames_per_batch": col.frames_per_batch,
        "total_frames": col.total_frames,
        "init_random_frames": col.init_random_frames,
    }
    if col.kind != "torchrl" and reason is None:
        collector = FrameCollector(env, agent.policy, act=agent.act, **frames)
    else:
        collector = Collector(
            env,
            agent.policy,
            **frames,
            policy_device=device,
            storing_device="cpu",
            auto_register_policy_transforms=False,
        )
    env_state = EnvState(collector)

    def after_resume(frames: int) -> str | None:
        if env_state.restored:
            return None
        return f"resume: {env_state.unsaved}; its episode restarts" + dropped_frames(cfg)

    return Collection(
        collector, lambda: iter(collector), {"collector": collector, "env_state": env_state}, after_resume
    )


def frame_collector_refusal(cfg: DictConfig, env: EnvBase) -> str | None:
    """Why this run cannot use :class:`~.frame_collector.FrameCollector` (``None`` where it can)."""
    if torch.device(cfg.device).type != "cpu":
        return f"it steps the policy on the CPU, and device={cfg.device}"
    reason = unsupported(env)
    return None if reason is None else f"FrameCollector cannot step env={cfg.env.name}: {reason}"


def ray_collection(
    cfg: DictConfig, env: EnvBase, agent: Agent, replay: Any, device: torch.device
) -> Collection:
    """TorchRL Ray collector workers; with the memory in a Ray actor they write straight into it."""
    service = replay.service if isinstance(replay, RemoteReplayBuffer) else None
    collector = make_ray_collector(cfg, env, agent.policy, replay_service=service)
    collector.update_policy_weights_(agent.policy)

    def after_resume(frames: int) -> str:
        collector.collected_frames = frames
        return "resume: the Ray collector workers start new episodes"  # n-step runs are local only

    return Collection(collector, lambda: collect(collector), {}, after_resume)


COLLECTOR_BUILDERS = {"local": local_collection, "ray": ray_collection}


def dropped_frames(cfg: DictConfig) -> str:
    """What a resume that restarts the episodes says of the n-step frames it drops
    (:class:`~.checkpoints.PendingFrames`)."""
    n = cfg.replay.n_steps
    return f"; the frames held back for their {n}-step future are dropped, not written" if n > 1 else ""
