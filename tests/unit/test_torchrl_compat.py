"""Every TorchRL private ``torchrl_impper/_torchrl_compat.py`` declares exists on the installed
TorchRL with the declared kind, and the compat functions still do what the package needs.

The objects are real: a prioritized buffer with a storage, a collector on CartPole, a
MultiStepTransform fed a rollout, a TorchRL Trainer, a DQNLoss. A failure names the TorchRL
version and the attribute.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import pytest
import torch
import torchrl
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, RoundRobinWriter, TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import GymEnv, MultiStepTransform, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss
from torchrl.trainers import Trainer

import torchrl_impper
from torchrl_impper import _torchrl_compat as compat
from torchrl_impper.objectives import ImpPERLoss

NEEDS_UPDATE = "torchrl_impper/_torchrl_compat.py needs updating"
# TorchRL's Trainer registers its own optimizer op through a stage it has deprecated
pytestmark = pytest.mark.filterwarnings("ignore:The 'optimizer' hook stage:FutureWarning")


def _fail(owner: str, message: str) -> str:
    return f"torchrl {torchrl.__version__}: {owner} {message}; {NEEDS_UPDATE}"


@pytest.fixture(scope="module")
def built() -> dict[type, Any]:
    """One real instance of each class the compat module declares privates of."""
    storage = LazyTensorStorage(8)
    sampler = PrioritizedSampler(8, alpha=0.6, beta=0.4, eps=1e-6)
    writer = RoundRobinWriter()
    buffer = TensorDictReplayBuffer(storage=storage, sampler=sampler, writer=writer, batch_size=4)
    buffer.extend(TensorDict(obs=torch.arange(6.0), batch_size=[6]))
    env = TransformedEnv(GymEnv("CartPole-v1"), StepCounter())  # as the trainers build it
    env.set_seed(0)
    collector = Collector(
        env, None, frames_per_batch=4, total_frames=8, auto_register_policy_transforms=False
    )
    next(iter(collector))
    transform = MultiStepTransform(n_steps=3, gamma=0.99)
    transform.inv(GymEnv("CartPole-v1").rollout(5))
    actor = QValueActor(
        MLP(in_features=4, out_features=2, num_cells=[8]), in_keys=["observation"], spec=env.action_spec
    )
    loss = DQNLoss(actor, action_space=env.action_spec)
    trainer = Trainer(
        collector=collector,
        total_frames=8,
        frame_skip=1,
        optim_steps_per_batch=1,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters()),
        progress_bar=False,
    )
    return {
        compat.Sampler: sampler,
        PrioritizedSampler: sampler,
        RoundRobinWriter: writer,
        Storage: storage,
        LazyTensorStorage: storage,
        compat.Transform: transform,
        MultiStepTransform: transform,
        Collector: collector,
        compat.GymWrapper: env.base_env,
        Trainer: trainer,
        compat.LossModule: loss,
        torch.nn.Module: loss,
        torch.Tensor: torch.zeros(3),
        "buffer": buffer,
    }


def _has(*names: str) -> Callable[[Any], bool]:
    return lambda value: all(hasattr(value, name) for name in names)


#: kind -> check of the value an instance holds under the name
VALUE_KINDS: dict[str, Callable[[Any], bool]] = {
    "sum tree": _has("query", "scan_lower_bound", "__getitem__", "__setitem__"),
    "min tree": _has("query", "__getitem__", "__setitem__"),
    "bool": lambda value: isinstance(value, bool),
    "int": lambda value: isinstance(value, int) and not isinstance(value, bool),
    "float": lambda value: isinstance(value, float),
    "generator or None": lambda value: value is None or isinstance(value, torch.Generator),
    "device or None": lambda value: value is None or isinstance(value, torch.device),
    "storage": lambda value: isinstance(value, Storage),
    "tensordict": lambda value: isinstance(value, TensorDictBase),
    "tensordict or None": lambda value: value is None or isinstance(value, TensorDictBase),
    "gymnasium env": lambda value: isinstance(value, gymnasium.Env),
    "list": lambda value: isinstance(value, list),
    "dict": lambda value: isinstance(value, dict),
    "dataclass": dataclasses.is_dataclass,
    "cursor or None": lambda value: value is None or isinstance(value, (int, slice, range, torch.Tensor)),
}

DECLARED = [
    pytest.param(cls, name, kind, id=f"{cls.__name__}.{name}")
    for cls, names in compat.PRIVATE_ATTRIBUTES.items()
    for name, kind in names.items()
]


@pytest.mark.parametrize(("cls", "name", "kind"), DECLARED)
def test_each_declared_private_exists_with_its_kind(built, cls, name, kind):
    owner = cls.__name__
    if kind in ("method", "property"):
        try:
            static = inspect.getattr_static(cls, name)
        except AttributeError:
            pytest.fail(_fail(owner, f"has no {name} ({kind})"))
        ok = isinstance(static, property) if kind == "property" else inspect.isfunction(static)
        assert ok, _fail(owner, f"has {name}, but it is a {type(static).__name__}, not a {kind}")
        return
    obj = built[cls]
    assert hasattr(obj, name), _fail(owner, f"has no {name} ({kind})")
    value = getattr(obj, name)
    assert VALUE_KINDS[kind](value), _fail(
        owner, f"has {name}, but it is a {type(value).__name__}, not a {kind}"
    )


def test_every_kind_is_checked():
    kinds = {kind for names in compat.PRIVATE_ATTRIBUTES.values() for kind in names.values()}
    assert kinds <= {"method", "property", *VALUE_KINDS}


def test_the_writer_finds_the_buffer_among_the_storage_entities(built):
    assert built["buffer"] in compat.attached_entities(built[Storage]), _fail(
        "Storage", "no longer lists its attached buffer in _attached_entities_iter()"
    )


def test_sum_tree_and_eps_give_the_stored_priorities(built):
    sampler = built[PrioritizedSampler]
    built["buffer"].update_priority(torch.arange(6), torch.arange(6.0))
    stored = torch.as_tensor(compat.sum_tree(sampler)[torch.arange(6).numpy()], dtype=torch.float64)
    expected = (torch.arange(6.0, dtype=torch.float64) + compat.priority_eps(sampler)) ** sampler.alpha
    torch.testing.assert_close(stored, expected, rtol=1e-6, atol=1e-7)
    assert compat.sum_tree(RoundRobinWriter()) is None


def test_collector_state_round_trips(built):
    collector = built[Collector]
    env = compat.training_env(collector)
    carrier, trajectories = compat.collector_state(collector)
    assert isinstance(env, gymnasium.Env) and isinstance(carrier, TensorDictBase)
    compat.load_collector_state(collector, carrier.clone(), trajectories)
    assert compat.training_env(collector) is env and (collector._carrier == carrier).all()
    assert compat.collector_state(collector)[1] == trajectories


def test_multistep_frames_are_the_frames_held_back(built):
    transform = built[MultiStepTransform]
    frames = compat.multistep_frames(transform)
    assert isinstance(frames, TensorDictBase) and frames.shape[-1] == transform.n_steps, _fail(
        "MultiStepTransform", "no longer keeps its last n_steps frames in _buffer"
    )
    compat.set_multistep_frames(transform, frames)
    assert compat.multistep_frames(transform) is frames


def test_register_first_runs_ahead_of_the_trainer_own_ops(built):
    trainer = built[Trainer]

    def first(batch: TensorDictBase) -> TensorDictBase:
        return batch

    trainer.register_op("process_optim_batch", lambda batch: batch)
    compat.register_first(trainer, first)
    op, _ = trainer._process_optim_batch_ops[0]
    assert op is first or getattr(op, "__wrapped__", None) is first, _fail(
        "Trainer", "no longer runs _process_optim_batch_ops in list order"
    )


def test_drop_updater_check_removes_exactly_the_updater_hook(built):
    loss = DQNLoss(built[compat.LossModule].value_network, action_space="one-hot")
    names = [getattr(hook, "__name__", "") for hook in loss._forward_pre_hooks.values()]
    assert compat._UPDATER_CHECK_HOOK in names, _fail(
        "LossModule", f"no longer registers a forward pre-hook named {compat._UPDATER_CHECK_HOOK}"
    )
    compat.drop_updater_check(loss)
    after = [getattr(hook, "__name__", "") for hook in loss._forward_pre_hooks.values()]
    assert sorted(after + [compat._UPDATER_CHECK_HOOK]) == sorted(names)


def test_unwrapped_forward_is_the_class_own_forward():
    forward = compat.unwrapped_forward(DQNLoss)
    assert forward.__qualname__ == "DQNLoss.forward", _fail(
        "LossModule", "no longer wraps forward with functools.wraps (no __wrapped__)"
    )
    assert ImpPERLoss.forward.__qualname__ == "ImpPERLoss.forward"
    assert not hasattr(ImpPERLoss.forward, "__wrapped__")


def test_tensor_version_counts_in_place_edits():
    tensor = torch.zeros(3)
    before = tensor._version
    tensor.add_(1)
    assert tensor._version == before + 1, _fail("torch.Tensor", "_version no longer counts in-place edits")


def test_storage_data_holds_every_slot(built):
    assert compat.storage_data(built[LazyTensorStorage]).shape == (8,)


@pytest.mark.parametrize(("name", "readers"), compat.PROTOCOLS.items())
def test_torchrl_still_reads_the_protocol_names(name, readers):
    for reader in readers:
        module_name, owner, function = reader.rsplit(".", 2)
        source = inspect.getsource(getattr(getattr(importlib.import_module(module_name), owner), function))
        assert f"loss.{name}" in source, _fail(reader, f"no longer reads loss.{name}")


def test_direct_reads_name_declared_privates_of_existing_modules():
    package = Path(torchrl_impper.__file__).parent
    declared = {name for names in compat.PRIVATE_ATTRIBUTES.values() for name in names}
    for module, name in compat.DIRECT_READS:
        assert (package / module).is_file() and name in declared, (module, name)


@pytest.mark.parametrize("frames", [6, 11, 16])  # part full, wrapped, wrapped onto slot 0
def test_restore_last_cursor_gives_a_rebuilt_buffer_the_last_slot_of_the_written_one(frames, tmp_path):
    """A buffer rebuilt from another's state_dict has no last cursor (TorchRL's checkpointer warns
    at dump); restored, its last written slot is the original's, and the dump is quiet."""
    import warnings

    def buffer() -> TensorDictReplayBuffer:
        return TensorDictReplayBuffer(storage=LazyTensorStorage(8), writer=RoundRobinWriter(), batch_size=2)

    def last_slot(cursor: Any) -> int:
        return int(torch.as_tensor(cursor).reshape(-1)[-1])

    written = buffer()
    for start in range(0, frames, 5):
        stop = min(start + 5, frames)
        written.extend(TensorDict(obs=torch.arange(float(start), stop), batch_size=[stop - start]))
    twin = buffer()
    twin.load_state_dict(written.state_dict())
    assert twin.storage._last_cursor is None
    compat.restore_last_cursor(twin.storage, twin.writer)
    assert last_slot(twin.storage._last_cursor) == last_slot(written.storage._last_cursor) == (frames - 1) % 8
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        twin.dump(tmp_path / "twin")
