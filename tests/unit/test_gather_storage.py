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


def cartpole_frames(count: int) -> TensorDict:
    """``count`` real CartPole transitions (random actions, seeded), with nested keys and several dtypes."""
    env = TransformedEnv(GymEnv("CartPole-v1"), StepCounter())
    env.append_transform(RewardSum())
    env.set_seed(0)
    torch.manual_seed(0)
    return env.rollout(count, break_when_any_done=False)


@pytest.fixture(scope="module")
def frames() -> TensorDict:
    return cartpole_frames(80)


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


def _same_memory(ours: GatherStorage, theirs: LazyTensorStorage) -> None:
    """Both storages hold the same slots, value for value, with the same length and last cursor."""
    assert len(ours) == len(theirs)
    assert torch.equal(torch.as_tensor(ours._last_cursor), torch.as_tensor(theirs._last_cursor))
    mine, reference = ours[: len(ours)], theirs[: len(theirs)]
    assert set(mine.keys(True, True)) == set(reference.keys(True, True))
    for key in reference.keys(True, True):
        assert mine[key].dtype == reference[key].dtype and torch.equal(mine[key], reference[key]), key


def test_per_frame_writes_hold_what_torchrl_s_storage_holds(frames: TensorDict) -> None:
    """The trainers' one-frame batches (the paper presets' frames_per_batch=1), 80 of them into
    50 slots: a write made per stored tensor leaves the memory, its length and its last cursor as
    TorchRL's TensorDict write does, through the wrap-around; so do batches of 7."""
    for size in (1, 7):
        ours = TensorDictReplayBuffer(storage=GatherStorage(CAPACITY), writer=RoundRobinWriter())
        theirs = TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), writer=RoundRobinWriter())
        for start in range(0, 77, size):
            ours.extend(frames[start : start + size])
            theirs.extend(frames[start : start + size])
            _same_memory(ours.storage, theirs.storage)


@pytest.mark.parametrize(
    "change",
    [
        lambda td: td.exclude("observation"),  # an entry fewer
        lambda td: td.set("extra", torch.zeros(len(td))),  # an entry more
        lambda td: td.set("observation", td["observation"].double()),  # another dtype
    ],
    ids=["missing", "extra", "dtype"],
)
def test_a_write_unlike_the_stored_entries_is_torchrl_s(frames: TensorDict, change) -> None:
    """A batch whose entries differ from the stored ones takes TorchRL's own write: the same
    result, or the same error (a dtype TorchRL's index_put refuses), as LazyTensorStorage."""
    ours = TensorDictReplayBuffer(storage=GatherStorage(CAPACITY), writer=RoundRobinWriter())
    theirs = TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), writer=RoundRobinWriter())
    ours.extend(frames[:10])
    theirs.extend(frames[:10])
    batch, outcomes = change(frames[10:13].clone()), []
    for rb in (ours, theirs):
        try:
            rb.extend(batch.clone())
            outcomes.append(None)
        except Exception as error:  # noqa: BLE001  (the two errors are compared)
            outcomes.append((type(error), str(error)))
    assert outcomes[0] == outcomes[1]
    assert len(ours.storage) == len(theirs.storage) == 13  # TorchRL counts the slots either way
    assert (ours.storage[:10] == theirs.storage[:10]).all()
    if outcomes[0] is None:  # the entries written compare; a stored entry the batch lacks stays unset
        mine, reference = ours.storage[10:13], theirs.storage[10:13]
        for key in set(batch.keys(True, True)) & set(reference.keys(True, True)):
            assert torch.equal(mine[key], reference[key]), key
