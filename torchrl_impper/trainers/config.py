"""Structured-config schemas for the Hydra app (registered in Hydra's ConfigStore).

The YAML files under ``configs/`` fill these dataclasses; Hydra type-checks every field at
compose time (``seed=abc`` fails with Hydra's message) and :func:`validate` checks the values
before any environment is built (``replay.alpha=-1`` fails with one line naming the field).

Each algorithm has its own schema (``algo_dqn_schema``, ``algo_ddpg_schema``, ..., listed in the
defaults of ``configs/algo/<name>.yaml``), so one algorithm's field set on the other
(``algo=ddpg algo.eps_frames=...``) fails at compose instead of being ignored. The replay
components (``replay.storage``, ``sampler``, ``writer``, ``schedule``, ``loss``) are ``_target_``
nodes typed ``Any``: their keys are their classes' constructor arguments, which :func:`validate`
checks against the classes themselves.

The schemas hold types, not values: every default is set once, in the YAML that owns it
(``configs/config.yaml`` for the run, ``configs/algo/<name>.yaml``, ``configs/replay/base.yaml``
and the scheme's file, ``configs/env/<name>.yaml``), and a field no YAML sets is ``MISSING``, so a
preset that forgets one fails at compose. The one exception is :class:`EnvConfig`'s kind-specific
options (``frame_skip``, ``noop_max``, ``max_episode_steps``, ``n``), which most env groups leave
out: their defaults live here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib.util
import os
import re
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, cast

from hydra.core.config_store import ConfigStore
from hydra.utils import get_object, instantiate
from omegaconf import MISSING, DictConfig, OmegaConf

from torchrl_impper.config_nodes import BUFFER_COMPONENTS, REPLAY_COMPONENTS, constructor_signature
from torchrl_impper.distributed.runtime import ray_missing
from torchrl_impper.trainers.component_nodes import component_nodes

ALGOS = ("dqn", "ddpg", "td3", "sac")
LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
BACKENDS = ("local", "ray")
REPLAY_TREES = ("auto", "torchrl", "tensor")  # replay.tree (trainers/build.py:tensor_tree_refusal)
COLLECTOR_KINDS = ("auto", "torchrl", "frames")  # collector.kind (trainers/build.py:local_collection)
MEMORIES = ("frames", "float")  # replay.memory: how image observations are stored
GUARD_CHOICES = ("all", "tensors")  # compile.guards (trainers/traced_values.py: guard_filter)


@dataclass
class AlgoConfig:
    """The fields every algorithm has."""

    name: str = MISSING  # dqn | ddpg | td3 | sac
    gamma: float = MISSING
    lr: float = MISSING  # critic / Q-network learning rate
    adam_eps: float = MISSING
    fused_adam: bool = MISSING  # false: PyTorch's default Adam loop (the rounding of runs before #32)
    grad_clip: float = MISSING  # max gradient norm
    hidden: list[int] = MISSING  # MLP layers (non-image envs)
    loss_function: str = MISSING  # l2 (paper eq. 12) | smooth_l1 | l1


@dataclass
class DQNConfig(AlgoConfig):
    double_dqn: bool = MISSING
    target_update_every: int = MISSING  # gradient steps between hard target copies
    eps_start: float = MISSING
    eps_end: float = MISSING
    eps_frames: int = MISSING  # env steps over which epsilon decays linearly


@dataclass
class ActorCriticConfig(AlgoConfig):
    """The fields DDPG, TD3 and SAC share."""

    actor_lr: float = MISSING
    target_tau: float = MISSING  # soft target update rate (paper: 0.01)
    weight_actor: bool = MISSING  # also apply the replay weights to the actor loss


@dataclass
class DDPGConfig(ActorCriticConfig):
    ou_sigma: float = MISSING
    ou_theta: float = MISSING
    noise_frames: int | None = MISSING  # env steps over which the OU noise scale anneals; null: never


@dataclass
class TD3Config(ActorCriticConfig):
    num_critics: int = MISSING  # Q-networks; the target takes their minimum
    policy_noise: float = MISSING  # target policy smoothing noise (action units)
    noise_clip: float = MISSING
    policy_delay: int = MISSING  # critic updates per actor and target update
    exploration_noise: float = MISSING  # sigma of the Gaussian exploration noise


@dataclass
class SACConfig(ActorCriticConfig):
    num_critics: int = MISSING
    alpha_init: float = MISSING  # initial entropy temperature (tuned towards entropy -|A|)


@dataclass
class EnvConfig:
    name: str = MISSING  # a gymnasium id, e.g. CartPole-v1, ALE/Pong-v5, Hopper-v5, MinAtar/Breakout-v0
    kind: str = MISSING  # a key of envs/make.py:ENV_MAKERS (classic, atari, mujoco, minatar, cliffwalk)
    # The kind-specific options: the one place their defaults live (most env groups leave them out)
    frame_skip: int = 4  # atari: frames per action
    noop_max: int = 30  # atari: up to this many no-ops at reset (train and eval)
    max_episode_steps: int | None = None  # None: the gymnasium default
    n: int = 10  # cliffwalk: states in the chain (Schaul et al. 2016 vary it from 2 to 16)
    solved_return: float | None = MISSING  # the task's solved score (gymnasium's reward_threshold):
    # eval.stop_return's default in configs/config.yaml; None: none
    eval_max_steps: int = MISSING  # eval.max_steps's default: the task's time limit


@dataclass
class ReplayConfig:
    """A replay scheme. ``configs/replay/base.yaml`` sets the shared fields (the one source of
    their values, so none has a default here); each scheme's YAML declares the components."""

    name: str = MISSING  # a label for run folders and plots (uniform, per, oracle, impper, ...)
    capacity: int = MISSING
    batch_size: int = MISSING
    alpha: float = MISSING
    beta: float = MISSING  # annealed linearly to beta_end over the training steps
    beta_end: float = MISSING
    eps: float = MISSING  # priority offset
    backend: str = MISSING  # local | ray: the memory (storage, sampler, writer) in one Ray actor
    tree: str = MISSING  # auto | torchrl | tensor: PER's sum tree inside the compiled step (build.py)
    refit_every: int = MISSING  # K: training steps between sweeps (impper)
    predict_every: int = MISSING  # D: training steps between predictions (impper)
    refresh_every: int = MISSING  # R: training steps between full refreshes (oracle)
    sweep_batch_size: int = MISSING
    n_steps: int = MISSING  # n-step returns (MultiStepTransform on the buffer); 1: one-step
    memory: str = MISSING  # frames | float: image envs' frames kept once as uint8, or float stacks
    storage: Any = MISSING  # _target_ nodes (see REPLAY_COMPONENTS)
    sampler: Any = MISSING
    writer: Any = MISSING
    schedule: Any = MISSING  # a ReplaySchedule, or a partial called with (buffer, td_error_fn)
    loss: Any = MISSING  # a partial of ImpPERLoss (its correction), called with the TorchRL loss


@dataclass
class CollectorConfig:
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING  # uniform-random actions before learning starts
    updates_per_batch: int = MISSING  # gradient steps per collected batch
    backend: str = MISSING  # local | ray: TorchRL's RayCollector over num_workers actors
    num_workers: int = MISSING  # ray: collector actors; frames_per_batch is split evenly among them
    num_envs: int = MISSING  # local: environments stepped together (gymnasium's vector env); batches
    # are [num_envs, frames_per_batch / num_envs] and go into the memory time-major
    kind: str = MISSING  # local: auto | torchrl | frames (FrameCollector; auto: wherever the run allows it)


@dataclass
class RayConfig:
    address: str | None = MISSING  # null: a private Ray on this machine (loopback); auto | ray://host:port
    num_cpus: int | None = MISSING  # the private instance's CPUs (null: all cores)
    worker_cpus: float = MISSING  # CPUs Ray reserves per collector worker
    buffer_cpus: float = MISSING  # CPUs Ray reserves for the replay actor
    log_to_driver: bool = MISSING  # print the workers' output in the learner's


@dataclass
class EvalConfig:
    every_frames: int = MISSING
    episodes: int = MISSING
    max_steps: int = MISSING
    stop_return: float | None = MISSING  # stop once the greedy return reaches this (None: never)
    env_seed_offset: int = MISSING  # the evaluation env is built with seed + env_seed_offset
    reseed_stride: int = MISSING  # evaluation k (1, 2, ...) reseeds it with seed + reseed_stride * k


@dataclass
class LoggerConfig:
    backend: str = MISSING  # csv | tensorboard | wandb | mlflow
    every_frames: int = MISSING
    project: str = MISSING


@dataclass
class CheckpointConfig:
    every_frames: int = MISSING  # 0: only at the end and on SIGINT/SIGTERM
    keep_last: int = MISSING
    trust_pickle: bool = MISSING  # resume loads pickled objects too (docs/training.md)


@dataclass
class CompileConfig:
    """TorchRL's ``sota-implementations`` keys: ``compile.compile`` runs the learner's step
    through ``torch.compile``, as one graph where the optimiser is one Adam
    (:mod:`~torchrl_impper.trainers.update`)."""

    compile: bool = MISSING
    compile_mode: str | None = MISSING  # torch.compile's mode: null (its default), max-autotune, ...
    guards: str = MISSING  # all: dynamo's guards; tensors: tensor guards + the step's check (traced_values)


@dataclass
class TrainConfig:
    algo: AlgoConfig = MISSING
    env: EnvConfig = MISSING
    replay: ReplayConfig = MISSING
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    ray: RayConfig = field(default_factory=RayConfig)
    compile: CompileConfig = field(default_factory=CompileConfig)
    seed: int = MISSING
    device: str = MISSING  # networks and learner batches; the sum-trees stay on the CPU
    num_threads: int = MISSING  # torch threads (two made small-network runs slower here)
    resume: bool = MISSING  # continue from the newest checkpoint in the run folder
    progress: bool = MISSING  # tqdm progress bar


ALGO_SCHEMAS = {"dqn": DQNConfig, "ddpg": DDPGConfig, "td3": TD3Config, "sac": SACConfig}


def unknown_keys(node: DictConfig, schema: type, path: str = "") -> list[tuple[str, list[str]]]:
    """The keys of ``node`` that ``schema`` (a dataclass) does not declare, searched through its
    nested schemas (``algo`` by ``algo.name``), each with the closest declared names. Hydra's
    struct mode refuses such a key, but a ``+key=value`` adds it, and no part of the run reads it;
    the replay components' nodes (typed ``Any``) are checked against their constructors instead."""
    hints = typing.get_type_hints(schema)
    if schema is TrainConfig and node.algo.name in ALGO_SCHEMAS:
        hints["algo"] = ALGO_SCHEMAS[node.algo.name]
    if schema is TrainConfig:
        hints["hydra"] = Any  # Hydra's own node, in a config composed with it (a sweep's jobs)
    names = [item.name for item in dataclasses.fields(schema)]
    found = []
    for key in map(str, node):
        if key not in hints:
            found.append((f"{path}{key}", difflib.get_close_matches(key, names, n=1)))
        elif dataclasses.is_dataclass(hints[key]) and isinstance(node[key], DictConfig):
            found += unknown_keys(node[key], cast(type, hints[key]), f"{path}{key}.")
    return found


def _path_part(text: str) -> str:
    return str(text).replace("/", "-")


def register_configs() -> None:
    """The schemas and the replay components' nodes
    (:func:`~torchrl_impper.trainers.component_nodes.component_nodes`) in Hydra's ConfigStore, and
    the resolver the run folder's name uses (``${impper.path_part:${env.name}}``: ``ALE/Pong-v5``
    -> ``ALE-Pong-v5``)."""
    OmegaConf.register_new_resolver("impper.path_part", _path_part, replace=True)
    store = ConfigStore.instance()
    store.store(name="train_schema", node=TrainConfig)
    # outside any group (configs/algo/<name>.yaml takes /algo_<name>_schema@_here_), so that
    # --help lists only the algorithms among the algo choices, and no component group
    for name, schema in ALGO_SCHEMAS.items():
        store.store(name=f"algo_{name}_schema", node=schema)
    for name, node in component_nodes().items():
        store.store(name=name, node=node)


COMPILE_MODES = (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _choice(name: str, value: Any, choices: tuple) -> None:
    _check(value in choices, f"{name}={value!r} is not one of {choices}")


def validate(cfg: Any) -> None:
    """Value checks Hydra's types cannot express; raises ``ValueError`` naming the field."""
    for key, near in unknown_keys(cfg, TrainConfig)[:1]:
        section = key.rpartition(".")[0]
        hint = f"did you mean {section + '.' if section else ''}{near[0]}?" if near else "drop it"
        raise ValueError(f"{key} is read by no part of the run (a key added with +): {hint}")
    algo, env, replay, col = cfg.algo, cfg.env, cfg.replay, cfg.collector
    _choice("algo.name", algo.name, ALGOS)
    _choice("logger.backend", cfg.logger.backend, LOGGERS)
    _choice("algo.loss_function", algo.loss_function, ("l2", "smooth_l1", "l1"))
    _choice("collector.backend", col.backend, BACKENDS)
    _choice("collector.kind", col.kind, COLLECTOR_KINDS)
    _choice("replay.backend", replay.backend, BACKENDS)
    _choice("replay.tree", replay.tree, REPLAY_TREES)
    _choice("replay.memory", replay.memory, MEMORIES)
    _choice("compile.compile_mode", cfg.compile.compile_mode, COMPILE_MODES)
    _check(
        cfg.compile.compile or cfg.compile.compile_mode is None,
        f"compile.compile_mode={cfg.compile.compile_mode} is read only when compiling: add "
        "compile.compile=true, or drop compile.compile_mode",
    )
    _choice("compile.guards", cfg.compile.guards, GUARD_CHOICES)
    if cfg.compile.guards != "all":
        _check(
            cfg.compile.compile,
            f"compile.guards={cfg.compile.guards} filters the compiled step's guards: add "
            "compile.compile=true, or drop compile.guards",
        )
    _check(0 <= algo.gamma <= 1, f"algo.gamma={algo.gamma} must be in [0, 1]")
    if "target_tau" in algo:
        _check(0 < algo.target_tau <= 1, f"algo.target_tau={algo.target_tau} must be in (0, 1]")
    if "eps_start" in algo:
        _check(0 <= algo.eps_end <= algo.eps_start <= 1, "need 0 <= algo.eps_end <= algo.eps_start <= 1")
    for name in ("lr", "actor_lr", "adam_eps", "grad_clip", "alpha_init"):
        if name in algo:
            _check(algo[name] > 0, f"algo.{name}={algo[name]} must be > 0")
    for name in ("policy_noise", "noise_clip", "exploration_noise"):
        if name in algo:
            _check(algo[name] >= 0, f"algo.{name}={algo[name]} must be >= 0")
    # the replay fields the trainer reads; the components check their own (_validate_components)
    _check(0 <= replay.beta_end <= 1, f"replay.beta_end={replay.beta_end} must be in [0, 1]")
    positive = {
        "replay.capacity": replay.capacity,
        "replay.batch_size": replay.batch_size,
        "replay.n_steps": replay.n_steps,
        "collector.num_envs": col.num_envs,
        **{
            f"algo.{name}": algo[name]
            for name in ("target_update_every", "eps_frames", "noise_frames", "num_critics", "policy_delay")
            if algo.get(name) is not None
        },
        "collector.total_frames": col.total_frames,
        "collector.frames_per_batch": col.frames_per_batch,
        "collector.updates_per_batch": col.updates_per_batch,
        "collector.num_workers": col.num_workers,
        "eval.episodes": cfg.eval.episodes,
        "eval.every_frames": cfg.eval.every_frames,
        "logger.every_frames": cfg.logger.every_frames,
        "checkpoint.keep_last": cfg.checkpoint.keep_last,
        "num_threads": cfg.num_threads,
        "env.frame_skip": env.frame_skip,
    }
    for name, value in positive.items():
        _check(value >= 1, f"{name}={value} must be >= 1")
    _check(col.init_random_frames >= 0, f"collector.init_random_frames={col.init_random_frames} must be >= 0")
    _check(cfg.checkpoint.every_frames >= 0, "checkpoint.every_frames must be >= 0")
    _check(
        replay.batch_size <= replay.capacity,
        f"replay.batch_size={replay.batch_size} must be <= replay.capacity={replay.capacity} (a batch "
        "is drawn from the items the memory holds): lower the batch or raise the capacity",
    )
    _check(
        col.init_random_frames >= replay.batch_size,
        f"collector.init_random_frames={col.init_random_frames} must be >= replay.batch_size="
        f"{replay.batch_size} (learning starts once a batch can be drawn)",
    )
    _check(
        col.total_frames > col.init_random_frames,
        f"collector.total_frames={col.total_frames} must be > collector.init_random_frames="
        f"{col.init_random_frames} (the first {col.init_random_frames} frames are random warm-up, and "
        "learning starts after them): raise collector.total_frames or lower collector.init_random_frames",
    )
    _validate_machine(cfg)
    # the checks above read the values alone; those below import the classes they check against
    # (torch, TorchRL), so a config that fails above is refused without loading them
    from torchrl_impper.envs import ENV_MAKERS

    _choice("env.kind", env.kind, tuple(ENV_MAKERS))
    _validate_components(replay)
    _validate_distribution(cfg)


# logger backends whose TorchRL logger imports a package of the same name (and pip name)
LOGGER_PACKAGES = ("tensorboard", "wandb", "mlflow")


def _validate_machine(cfg: Any) -> None:
    """What this machine must have for the run: a GPU for ``device=cuda``, the logger's package."""
    device = str(cfg.device)
    if device.startswith("cuda"):
        import torch  # imported here: validation of a CPU run does not need it

        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        suffix = device.partition(":")[2]
        index = int(suffix) if suffix.isdigit() else 0
        _check(
            index < count,
            f"device={device} but this machine has "
            + (f"{count} CUDA device(s)" if count else f"no CUDA GPU (torch {torch.__version__})")
            + ": use device=cpu, or run on a machine with a GPU and a CUDA build of torch",
        )
    if cfg.logger.backend in LOGGER_PACKAGES:
        package = cfg.logger.backend
        _check(
            importlib.util.find_spec(package) is not None,
            f"logger.backend={package} needs the {package} package, which is not installed: "
            f"pip install {package} (or logger.backend=csv)",
        )


def _shared_field_checks() -> dict[str, Callable[[str, Any], object]]:
    """The shared replay fields (``configs/replay/base.yaml``) that only some schemes' components
    read, each with the check of a class that reads it. A field this scheme's components do not
    read is checked with it all the same (a preset sets these for every scheme of a sweep): a bad
    value is refused whatever the scheme, and a valid one that nothing reads stays what
    ``base.yaml`` says it is, unused."""
    from torchrl_impper.replay import ImpPERSchedule, RealPrioritySchedule
    from torchrl_impper.replay.checks import check_alpha, check_beta, check_eps

    return {
        "alpha": lambda name, value: check_alpha(value),  # the prioritized samplers'
        "beta": lambda name, value: check_beta(value),
        "eps": lambda name, value: check_eps(value),
        **{
            name: ImpPERSchedule.OPTION_CHECKS[name]
            for name in ("refit_every", "predict_every", "sweep_batch_size")
        },
        "refresh_every": RealPrioritySchedule.OPTION_CHECKS["refresh_every"],
    }


def _validate_components(replay: DictConfig) -> None:
    """Every replay component names an importable class whose constructor takes the node's keys,
    and the class checks their values: the ones the buffer builds (storage, sampler, writer) are
    built once here, and those built later, once the buffer or the loss exists (schedule, loss),
    check them with their ``check_options``. A bad value fails with the class's own message,
    prefixed with the node, or with the shared field the node takes it from
    (``replay.alpha=-1``: ``replay.alpha (replay.sampler's alpha): alpha must be ...``)."""
    _check(
        not OmegaConf.is_missing(replay, "name"),
        "replay=base is the fields the replay schemes share, not a scheme: pick a scheme "
        "(e.g. replay=impper; configs/replay/)",
    )
    for name in REPLAY_COMPONENTS:
        path = f"replay.{name}"
        _check(
            not OmegaConf.is_missing(replay, name), f"{path} is not set: replay={replay.name} must declare it"
        )
        node = replay[name]
        _check(
            isinstance(node, DictConfig) and "_target_" in node, f"{path} needs a _target_ (a class to build)"
        )
        try:
            target = get_object(node._target_)
        except Exception as err:  # Hydra's message says which import failed
            raise ValueError(f"{path}._target_={node._target_!r} cannot be imported: {err}") from None
        arguments = {key: value for key, value in node.items() if not str(key).startswith("_")}
        try:
            constructor_signature(target).bind_partial(**arguments)
        except TypeError as err:
            raise ValueError(f"{path}: {node._target_} does not take these arguments ({err})") from None
        try:
            if name in BUFFER_COMPONENTS:
                made = instantiate(node)
                if isinstance(made, partial):
                    made()
            elif hasattr(target, "check_options"):
                target.check_options(**arguments)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{_source(node, path, err)}: {err}") from None
    read = {field for name in REPLAY_COMPONENTS for field in _shared_fields(replay[name]).values()}
    for field_name, check in _shared_field_checks().items():
        if field_name not in read:
            try:
                check(field_name, replay[field_name])
            except (TypeError, ValueError) as err:
                raise ValueError(
                    f"replay.{field_name} (read by no component of replay={replay.name}): {err}"
                ) from None


SHARED = re.compile(r"\$\{\.\.(\w+)\}")  # a component's argument taken from a shared field


def _shared_fields(node: DictConfig) -> dict[str, str]:
    """The arguments a component node takes from shared fields (``alpha: ${..alpha}``): argument
    -> field."""
    raw = cast(dict, OmegaConf.to_container(node, resolve=False))
    return {
        key: match[1]
        for key, value in raw.items()
        if isinstance(value, str) and (match := SHARED.fullmatch(value))
    }


def _source(node: DictConfig, path: str, err: Exception) -> str:
    """Where the value a component refused comes from: the shared field (``replay.alpha``) when
    the refused argument (:attr:`~torchrl_impper.replay.checks.OptionError.option`) is one the
    node takes as ``${..alpha}``, else the node (``replay.sampler``)."""
    argument = getattr(err, "option", None)
    shared = _shared_fields(node).get(argument) if isinstance(argument, str) else None
    return f"replay.{shared} ({path}'s {argument})" if shared else path


def _validate_distribution(cfg: Any) -> None:
    """Ray installed when asked for, workers that divide the batch and fit the private Ray."""
    col, ray_cfg = cfg.collector, cfg.ray
    for option in (f"collector.backend={col.backend}", f"replay.backend={cfg.replay.backend}"):
        if option.endswith("=ray"):
            missing = ray_missing(option)
            _check(missing is None, missing or "")
    _check(
        cfg.replay.backend == "local" or cfg.replay.tree != "tensor",
        "replay.tree=tensor draws from the memory inside this process's learner step: use "
        "replay.backend=local, or replay.tree=auto",
    )
    _check(
        col.backend == "local" or col.kind != "frames",
        "collector.kind=frames steps the env in this process: use collector.backend=local, or "
        "collector.kind=auto",
    )
    if col.backend == "local":
        _check(
            col.num_workers == 1,
            f"collector.num_workers={col.num_workers} needs collector.backend=ray "
            "(a local run has one collector)",
        )
        from torchrl_impper.envs import ENV_MAKERS

        blocker = ENV_MAKERS[cfg.env.kind].no_vector_env
        _check(
            col.num_envs == 1 or blocker is None,
            f"collector.num_envs={col.num_envs} does not build for env.kind={cfg.env.kind} ({blocker}): "
            f"use collector.num_envs=1, or collector.backend=ray collector.num_workers={col.num_envs} "
            "(one env per Ray worker)",
        )
        _check(
            col.frames_per_batch % col.num_envs == 0,
            f"collector.frames_per_batch={col.frames_per_batch} must be a multiple of collector.num_envs="
            f"{col.num_envs} (every environment steps the same number of times per batch)",
        )
        return
    _check(
        col.num_envs == 1,
        f"collector.num_envs={col.num_envs} needs collector.backend=local; with Ray, use "
        "collector.num_workers",
    )
    _check(
        cfg.replay.n_steps == 1,
        f"replay.n_steps={cfg.replay.n_steps} needs collector.backend=local: Ray workers' batches "
        "arrive interleaved, and n-step returns need each trajectory's frames in order",
    )
    _check(
        col.frames_per_batch % col.num_workers == 0,
        f"collector.frames_per_batch={col.frames_per_batch} must be a multiple of collector.num_workers="
        f"{col.num_workers} (each worker collects an equal share of a batch)",
    )
    for name in ("worker_cpus", "buffer_cpus"):
        _check(getattr(ray_cfg, name) >= 0, f"ray.{name}={getattr(ray_cfg, name)} must be >= 0")
    if ray_cfg.address is None:
        cpus = ray_cfg.num_cpus if ray_cfg.num_cpus is not None else os.cpu_count()
        wanted = col.num_workers * ray_cfg.worker_cpus + ray_cfg.buffer_cpus
        _check(
            wanted <= cpus,
            f"collector.num_workers={col.num_workers} x ray.worker_cpus={ray_cfg.worker_cpus} + "
            f"ray.buffer_cpus={ray_cfg.buffer_cpus} = {wanted} CPUs, more than the {cpus} of this "
            "Ray instance: lower ray.worker_cpus (e.g. 0.5) or join a cluster (ray.address=auto)",
        )
