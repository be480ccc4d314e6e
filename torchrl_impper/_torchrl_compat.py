"""The one module that reaches into TorchRL's (and torch's) private attributes.

TorchRL 0.14.1 has no public route for what the functions below read or write; each says why.
:data:`PRIVATE_ATTRIBUTES` declares, by the class that defines them, every private the project
relies on: the ones these functions use, and the ones the project's subclasses use as their own
(the Imp-PER sampler's hot path reads its trees directly, without a call in between).
``tests/unit/test_torchrl_compat.py`` checks each on the installed TorchRL, and
``tests/unit/test_private_access.py`` checks that no other module reaches a private that is not
declared here. docs/api.md ("Private TorchRL access") lists them with the upstream requests.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, RoundRobinWriter
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import GymWrapper, MultiStepTransform, Transform
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.trainers import Trainer

#: TorchRL class -> {private name the project relies on: its kind ("method", "property", or the
#: value's kind)}. Subclasses of a class here may use its names as their own.
PRIVATE_ATTRIBUTES: dict[type, dict[str, str]] = {
    Sampler: {"_rng": "generator or None", "_empty": "method"},
    PrioritizedSampler: {
        "_sum_tree": "sum tree",
        "_min_tree": "min tree",
        "_max_priority": "property",
        "_max_priority_within_buffer": "bool",
        "_max_capacity": "int",
        "_alpha": "float",
        "_beta": "float",
        "_eps": "float",
        "_device": "device or None",  # the tensor tree's sampler (replay/tensor_sampler.py) too
        "_init": "method",
        "_retransform_priority_trees": "method",
        "_STATE_SCHEMA_VERSION": "int",
    },
    RoundRobinWriter: {
        "_write_count": "int",
        "_cursor": "property",
        "_storage": "storage",
        "_mark_update_entities": "method",
    },
    Storage: {"_attached_entities_iter": "method", "_bump_mutation_revision": "method"},
    LazyTensorStorage: {
        "_storage": "tensordict",
        "_init": "method",
        "_len": "property",
        "_empty": "method",
        "_last_cursor": "cursor or None",
        "_set_last_cursor": "method",
        "_get_new_len": "method",
    },
    Transform: {"_call": "method", "_apply_transform": "method", "_reset": "method"},
    MultiStepTransform: {"_buffer": "tensordict or None"},
    Collector: {"_carrier": "tensordict", "_traj_pool": "property"},
    GymWrapper: {"_env": "gymnasium env"},
    Trainer: {"_process_optim_batch_ops": "list"},
    LossModule: {"_AcceptedKeys": "dataclass"},
    TargetNetUpdater: {"_sources": "property", "_targets": "property"},
    torch.nn.Module: {"_modules": "dict", "_forward_pre_hooks": "dict"},
    torch.Tensor: {"_version": "int"},
}

#: (module path inside the package, private name) read on an object other than ``self`` outside
#: this module: only where a call in between would slow a hot path.
DIRECT_READS: frozenset[tuple[str, str]] = frozenset(
    {("replay/sampler.py", "_version")}  # torch has no public read of a tensor's in-place counter
)

#: Private names TorchRL's own code reads on a loss the project hands it, so the project's losses
#: define them: name -> the TorchRL functions that read it.
PROTOCOLS: dict[str, tuple[str, ...]] = {
    "_action_spec": (
        "torchrl.trainers.algorithms.sac.SACTrainer._pass_action_spec_from_collector_to_loss",
        "torchrl.trainers.algorithms.cql.CQLTrainer._pass_action_spec_from_collector_to_loss",
    ),
}

# The name TorchRL gives LossModule's forward pre-hook (``objectives/common.py``).
_UPDATER_CHECK_HOOK = "_updater_check_forward_prehook"


def attached_entities(storage: Storage) -> list:
    """The replay buffers attached to ``storage``. ``Storage.attach`` is public; the list it
    appends to is not (RoundRobinWriter walks it the same way to mark updates)."""
    return storage._attached_entities_iter()


def sum_tree(sampler: Sampler) -> Any:
    """A ``PrioritizedSampler``'s sum-tree of ``(p + eps) ** alpha``, ``None`` for other samplers
    (a remote one). TorchRL has no public read of the stored tree values."""
    return sampler._sum_tree if isinstance(sampler, PrioritizedSampler) else None


def priority_eps(sampler: PrioritizedSampler) -> float:
    """The ``eps`` of ``(p + eps) ** alpha``: ``alpha`` and ``beta`` are public properties,
    ``eps`` is not."""
    return sampler._eps


def training_env(collector: Any) -> Any:
    """The gymnasium env (or vector env) a single-env collector steps (:func:`gymnasium_env`)."""
    return gymnasium_env(collector.env)


def gymnasium_env(env: Any) -> Any:
    """The gymnasium env (or vector env) under a TorchRL ``TransformedEnv`` over a ``GymEnv``:
    ``GymWrapper`` keeps it in ``_env``, with no public read."""
    return env.base_env._env


def collector_state(collector: Collector) -> tuple[TensorDictBase, dict]:
    """``(carried step, trajectory-id counter state)`` of a single-env collector, for a resume
    mid-episode. ``Collector.state_dict`` keeps neither: not the step it carries to the next batch,
    and ``load_state_dict`` starts a new trajectory id."""
    return collector._carrier, collector._traj_pool.state_dict()


def load_collector_state(collector: Collector, carrier: TensorDictBase, trajectories: dict) -> None:
    """Puts back what :func:`collector_state` returned."""
    collector._carrier = carrier
    collector._traj_pool.load_state_dict(trajectories)


def multistep_frames(transform: MultiStepTransform) -> TensorDictBase | None:
    """The last ``n_steps`` frames ``MultiStepTransform`` holds back until their future arrives:
    a plain attribute, outside its ``state_dict``."""
    return transform._buffer


def set_multistep_frames(transform: MultiStepTransform, frames: TensorDictBase | None) -> None:
    """Puts back what :func:`multistep_frames` returned."""
    transform._buffer = frames


def register_first(trainer: Trainer, op: Any) -> None:
    """Registers ``op`` as the trainer's first ``process_optim_batch`` op (ahead of the sample).

    ``Trainer.register_op`` only appends; the list it appends to is the only way to reorder.
    """
    ops = getattr(trainer, "_process_optim_batch_ops", None)
    if ops is None:
        raise RuntimeError(
            f"{type(trainer).__name__} has no _process_optim_batch_ops (TorchRL 0.14.1 Trainer's "
            "list of process_optim_batch ops): torchrl_impper/_torchrl_compat.py needs updating "
            "for this TorchRL."
        )
    trainer.register_op("process_optim_batch", op)
    ops.insert(0, ops.pop())


def drop_updater_check(loss: LossModule) -> None:
    """Removes LossModule's forward pre-hook that warns when no target updater is registered.
    ``LossModule.__init__`` registers it without keeping the handle, so only nn.Module's hook
    dict can remove it."""
    hooks = loss._forward_pre_hooks
    for handle, hook in list(hooks.items()):
        if getattr(hook, "__name__", "") == _UPDATER_CHECK_HOOK:
            del hooks[handle]


def unwrapped_forward(cls: type[LossModule]) -> Any:
    """``cls.forward`` without the exploration- and recurrent-mode contexts LossModule's
    metaclass wraps around every ``forward`` (no switch turns the wrapping off)."""
    return cls.forward.__wrapped__


def action_spec(loss: LossModule) -> Any:
    """A loss's ``_action_spec`` (SAC, CQL: no public read; ``AttributeError`` if it keeps none)."""
    return loss._action_spec


def set_action_spec(loss: LossModule, value: Any) -> None:
    """Sets a loss's ``_action_spec``, as TorchRL's SAC and CQL trainers do."""
    loss._action_spec = value


def storage_data(storage: LazyTensorStorage) -> TensorDictBase:
    """Every slot of a tensor storage, filled or not (indexing returns the filled ones only)."""
    return storage._storage


def restore_last_cursor(storage: LazyTensorStorage, writer: RoundRobinWriter) -> None:
    """Gives a storage filled by ``load_state_dict`` the last cursor its writes would have left.

    TorchRL's storage records the slots of its latest ``set`` (``_last_cursor``), which its
    checkpointer reads to shift save hooks, and its ``state_dict`` does not carry it: a buffer
    rebuilt from a state (the learner's twin of a Ray replay actor) warned "last_cursor is None"
    at every dump. The shift reads only the last slot, which is the one before the writer's
    cursor. No public setter exists.
    """
    if len(storage):
        storage._last_cursor = (writer._cursor - 1) % storage.max_size


def write_leaves(
    storage: LazyTensorStorage,
    cursor: torch.Tensor,
    data: TensorDictBase,
    pairs: Sequence[tuple[Any, Any]],
    *,
    set_cursor: bool,
    at: Any = None,
) -> None:
    """``storage.set(cursor, data, set_cursor=...)`` for an initialized, unlocked storage, given
    ``pairs`` (``(stored tensor, data's value)`` for every stored tensor, matched key for key and
    dtype for dtype; or NumPy views of both, with ``at`` the cursor's array): TorchRL's bookkeeping
    (the last cursor and the length when ``set_cursor``, the mutation revision) with the write
    done as one ``store[cursor] = value`` per stored tensor, which is what
    ``TensorDict.__setitem__`` does for each after its checks of keys, batch size and device
    (``GatherStorage``, which has checked them)."""
    if set_cursor:
        storage._set_last_cursor(cursor)
        storage._get_new_len(data, cursor)
    index = cursor if at is None else at
    for store, value in pairs:
        store[index] = value
    storage._bump_mutation_revision()


def unchecked_tensordict(tree: dict[str, Any], batch_size: torch.Size) -> TensorDict:
    """A TensorDict over ``tree`` (tensors and nested dicts of them, each with ``batch_size`` as its
    leading shape) built without TensorDict's per-entry validation. tensordict's public
    constructor checks each entry's shape and device again; the storage's gather hands it tensors
    it just indexed out of a validated TensorDict, so only the private ``_new_unsafe`` skips the
    work (``GatherStorage``)."""
    return TensorDict._new_unsafe(
        {
            key: unchecked_tensordict(value, batch_size) if isinstance(value, dict) else value
            for key, value in tree.items()
        },
        batch_size=batch_size,
    )


def set_trace_autograd_ops(on: bool) -> bool:
    """Sets dynamo's ``trace_autograd_ops`` (torch 2.14: with it, ``torch.autograd.grad`` inside a
    compiled function is traced into its graph instead of breaking it; no public setting does
    this) and returns the value it had. Read when a function is traced, not when it runs."""
    config = torch._dynamo.config
    before = config.trace_autograd_ops
    config.trace_autograd_ops = on
    return before


def compiled_graph_count() -> int:
    """How many graphs dynamo has made in this process (``counters["stats"]["unique_graphs"]``,
    which ``torch._dynamo.utils`` keeps and no public function reports)."""
    from torch._dynamo.utils import counters

    return counters["stats"]["unique_graphs"]


@contextmanager
def compile_watch(on_start: Callable[[], None], on_end: Callable[[], None]) -> Iterator[None]:
    """Calls ``on_start`` when dynamo starts compiling (tracing a frame, then Inductor) and
    ``on_end`` when it is done, while the ``with`` body runs (``torch._dynamo.callback``'s
    handler, which no public function exposes)."""
    from torch._dynamo.callback import callback_handler

    start, end = (lambda args: on_start()), (lambda args: on_end())
    callback_handler.register_start_callback(start)
    callback_handler.register_end_callback(end)
    try:
        yield
    finally:
        callback_handler.remove_start_callback(start)
        callback_handler.remove_end_callback(end)
