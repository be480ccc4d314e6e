"""``GatherStorage``: a read by slots returns the transitions written to those slots, as TorchRL's
``LazyTensorStorage`` does, and every other read is TorchRL's own."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RoundRobinWriter, TensorDictReplayBuffer
from torchrl.envs import GymEnv, RewardSum, StepCounter, TransformedEnv

from torchrl_impper import GatherStorage

CAPACITY = 50


@pytest.fixture(scope="module")
def frames() -> TensorDict:
    """80 real CartPole transitions (random actions), with nested keys and several dtypes."""
    env = TransformedEnv(GymEnv("CartPole-v1"), StepCounter())
    env.append_transform(RewardSum())
    env.set_seed(0)
    torch.manual_seed(0)
    return env.rollout(80, break_when_any_done=False)


def _buffers(data: TensorDict) -> tuple[TensorDictReplayBuffer, TensorDictReplayBuffer]:
    ours = TensorDictReplayBuffer(storage=GatherStorage(CAPACITY), writer=RoundRobinWriter())
    theirs = TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), writer=RoundRobinWriter())
    ours.extend(data)
    theirs.extend(data)
    return ours, theirs


def _expected(data: TensorDict, slots: torch.Tensor) -> TensorDict:
    """What a round-robin memory of CAPACITY slots holds at ``slots`` after writing ``data``: the
    last write to each slot, i.e. transition ``t`` with ``t % CAPACITY == slot``."""
    written = torch.arange(len(data))
    last = torch.stack([written[written % CAPACITY == s].max() for s in slots.tolist()])
    return data[last]


@pytest.mark.parametrize("count", [30, 80])  # partly filled; wrapped around
def test_slot_reads_return_the_written_transitions(frames: TensorDict, count: int) -> None:
    data = frames[:count]
    ours, theirs = _buffers(data)
    generator = torch.Generator().manual_seed(1)
    for _ in range(5):
        slots = torch.randint(0, len(ours), (16,), generator=generator)
        got = ours.storage.get(slots)
        want = _expected(data, slots)
        assert set(got.keys(True, True)) == set(want.keys(True, True))
        for key in want.keys(True, True):
            assert got[key].dtype == want[key].dtype and torch.equal(got[key], want[key]), key
        assert (got == theirs.storage.get(slots)).all()
        assert got.batch_size == torch.Size([16])
        got["observation"].zero_()  # a copy: the memory is untouched
        assert torch.equal(ours.storage.get(slots)["observation"], want["observation"])


@pytest.mark.parametrize(
    "index",
    [slice(2, 9), 3, torch.tensor([-1, 0]), torch.tensor([[0, 1], [2, 3]]), torch.tensor([]).long()],
    ids=["slice", "int", "negative", "2-d", "empty"],
)
def test_other_reads_are_torchrl_s(frames: TensorDict, index) -> None:
    ours, theirs = _buffers(frames[:30])
    assert (ours.storage.get(index) == theirs.storage.get(index)).all()


def test_out_of_range_slots_raise_as_torchrl(frames: TensorDict) -> None:
    ours, theirs = _buffers(frames[:30])
    beyond = torch.tensor([0, 30])  # slot 30 is allocated but never written
    with pytest.raises(IndexError) as torchrl_error:
        theirs.storage.get(beyond)
    with pytest.raises(IndexError) as our_error:
        ours.storage.get(beyond)
    assert str(our_error.value) == str(torchrl_error.value)


def test_reads_follow_a_loaded_state(frames: TensorDict) -> None:
    source, _ = _buffers(frames[:40])
    target, _ = _buffers(frames[40:])
    slots = torch.arange(10)
    target.storage.get(slots)  # caches the storage's tensors
    target.storage.load_state_dict(source.storage.state_dict())
    assert (target.storage.get(slots) == frames[:10]).all()


def test_excluded_entries_are_not_stored(frames: TensorDict) -> None:
    storage = GatherStorage(CAPACITY, exclude=["step_count", "episode_reward", "collector"])
    rb = TensorDictReplayBuffer(storage=storage, writer=RoundRobinWriter())
    data = frames[:30]
    rb.extend(data)
    kept = set(storage.get(torch.arange(30)).keys(True, True))
    dropped = {
        key
        for key in data.keys(True, True)
        if (key[-1] if isinstance(key, tuple) else key) in ("step_count", "episode_reward")
        or (isinstance(key, tuple) and key[0] == "collector")
    }
    assert dropped >= {"step_count", ("next", "step_count"), "episode_reward", ("next", "episode_reward")}
    assert kept == set(data.keys(True, True)) - dropped
    for key in kept:
        assert torch.equal(storage.get(torch.arange(30))[key], data[key])
    rb.extend(frames[30:40])  # later writes drop the same entries
    assert set(storage.get(torch.arange(40)).keys(True, True)) == kept


def test_exclude_refuses_what_is_not_a_name() -> None:
    with pytest.raises(ValueError, match="exclude takes entry names"):
        GatherStorage(CAPACITY, exclude=["step_count", 3])
