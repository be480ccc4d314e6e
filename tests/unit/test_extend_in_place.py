"""``extend_in_place``: the trainers' write of a collector batch leaves the buffer as
``rb.extend`` does, bit for bit, and hands every buffer or batch it does not run to ``rb.extend``."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, UnsqueezeTransform

from tests.unit.test_gather_storage import cartpole_frames
from tests.unit.test_refusals_leave_state import assert_same
from torchrl_impper import (
    GatherStorage,
    ImpPERSampler,
    TensorImpPERSampler,
    TensorPrioritizedSampler,
    TimestampWriter,
)
from torchrl_impper.replay.writer import extend_in_place

CAPACITY = 50


@pytest.fixture(scope="module")
def frames() -> TensorDict:
    return cartpole_frames(90)


SAMPLERS = {
    "uniform": lambda: None,
    "per_tensor": lambda: TensorPrioritizedSampler(CAPACITY, 0.6, 0.4),
    "impper": lambda: ImpPERSampler(CAPACITY, 0.6, 0.4),
    "impper_tensor": lambda: TensorImpPERSampler(CAPACITY, 0.6, 0.4),
}


def buffer(sampler, storage=None, **kwargs) -> TensorDictReplayBuffer:
    storage = (
        GatherStorage(CAPACITY, exclude=["step_count", "episode_reward"]) if storage is None else storage
    )
    extra = {} if sampler is None else {"sampler": sampler}
    return TensorDictReplayBuffer(storage=storage, writer=TimestampWriter(), batch_size=8, **extra, **kwargs)


def same_buffers(theirs: TensorDictReplayBuffer, ours: TensorDictReplayBuffer) -> None:
    """The filled slots, bit for bit (a slot never written holds whatever memory it was given),
    the writer's and the sampler's states and the storage's length and last cursor."""
    assert len(theirs) == len(ours)
    assert_same(theirs.storage[: len(theirs)], ours.storage[: len(ours)], "storage")
    assert_same(theirs.writer.state_dict(), ours.writer.state_dict(), "writer")
    assert_same(theirs.sampler.state_dict(), ours.sampler.state_dict(), "sampler")
    last = (torch.as_tensor(rb.storage._last_cursor) for rb in (theirs, ours))  # not in the state
    assert torch.equal(*last)


def write(frames: TensorDict, rb: TensorDictReplayBuffer, extend, size: int) -> list[TensorDict]:
    """Batches of ``size`` through a wrap of the memory, with a priority write between them;
    returns each batch as the call left it, with the slots it returned under ``"slots"``."""
    batches = []
    for start in range(0, 84, size):
        batch = frames[start : start + size].clone()
        batch["slots"] = extend(rb, batch)
        batches.append(batch)
        if start:  # (a no-op for the uniform sampler)
            rb.update_priority(torch.tensor([0, len(rb) - 1]), torch.tensor([0.5, 2.0 + start]))
    return batches


@pytest.mark.parametrize("storage", ["gather", "lazy"])
@pytest.mark.parametrize("size", [1, 7], ids=["one frame", "seven frames"])
@pytest.mark.parametrize("name", SAMPLERS)
def test_it_leaves_the_buffer_as_extend_does(frames: TensorDict, name: str, size: int, storage: str) -> None:
    """The same batches into two buffers, one by ``rb.extend`` and one in place: the same slots
    returned, and the storage, the writer and the sampler in the same state, bit for bit."""
    make = (lambda: None) if storage == "gather" else (lambda: LazyTensorStorage(CAPACITY))
    theirs, ours = (buffer(SAMPLERS[name](), make()) for _ in range(2))
    want = write(frames, theirs, lambda rb, data: rb.extend(data), size)
    got = write(frames, ours, extend_in_place, size)
    assert_same([batch["slots"] for batch in want], [batch["slots"] for batch in got], "index")
    assert all("timestamp" in batch.keys() for batch in got[1:])  # written in place, not by extend
    assert_same(theirs.state_dict(), ours.state_dict())  # every slot is written by the wrap
    same_buffers(theirs, ours)


def test_it_sets_the_stamp_in_the_batch_itself(frames: TensorDict) -> None:
    """Where ``rb.extend`` stamps a shallow copy, this stamps the batch it is given (the writer's
    clock: the k-th frame ever written has timestamp k)."""
    rb = buffer(ImpPERSampler(CAPACITY, 0.6, 0.4))
    rb.extend(frames[:3].clone())  # the first write initialises the buffer through extend
    batch = frames[3:5].clone()
    extend_in_place(rb, batch)
    assert batch["timestamp"].tolist() == [4, 5]


class Subclassed(TensorDictReplayBuffer):
    """A buffer class of its own (TorchRL's ``RayReplayBuffer`` is a ``ReplayBuffer`` subclass)."""


@pytest.mark.parametrize(
    "case",
    ["a transform", "priorities in the batch", "a delayed-init buffer", "a subclass of the buffer"],
)
def test_what_it_does_not_run_goes_through_extend(frames: TensorDict, case: str) -> None:
    """A buffer with a transform, a batch holding the buffer's priorities, the first write into a
    buffer that initialises on it and a subclass (whose ``extend`` is its own, as Ray's proxy's
    is): ``rb.extend``'s own result, and the caller's batch untouched, as ``rb.extend`` leaves it."""

    def make() -> TensorDictReplayBuffer:
        sampler = ImpPERSampler(CAPACITY, 0.6, 0.4)
        if case == "a subclass of the buffer":
            return Subclassed(storage=GatherStorage(CAPACITY), sampler=sampler, writer=TimestampWriter())
        if case == "a transform":
            unsqueeze = UnsqueezeTransform(-1, in_keys_inv=["observation"], out_keys_inv=["observation"])
            return buffer(sampler, transform=Compose(unsqueeze))
        return buffer(sampler, delayed_init=case == "a delayed-init buffer")

    theirs, ours = make(), make()
    if case != "a delayed-init buffer":
        for rb in (theirs, ours):
            rb.extend(frames[:4].clone())
    batch = frames[4:7].clone()
    if case == "priorities in the batch":
        batch.set("td_error", torch.tensor([0.5, 3.0, 1.5]))
    given = batch.clone()
    assert torch.equal(theirs.extend(batch.clone()), extend_in_place(ours, batch))
    same_buffers(theirs, ours)
    assert "timestamp" not in batch.keys() and (batch == given).all()


def test_per_tensor_writes_of_a_dtype_numpy_lacks_equal_torchrl_s(frames: TensorDict) -> None:
    """A stored bfloat16 entry has no NumPy view: the storage writes every tensor with torch's
    indexing instead, and holds what TorchRL's storage holds."""
    data = frames.clone()
    data["observation"] = data["observation"].bfloat16()
    theirs = buffer(None, storage=LazyTensorStorage(CAPACITY))
    ours = buffer(None)
    ours.storage.exclude = ()  # store everything, as the LazyTensorStorage does
    for start in range(84):
        theirs.extend(data[start : start + 1].clone())
        extend_in_place(ours, data[start : start + 1].clone())
    assert not ours.storage.writes_through_numpy
    same_buffers(theirs, ours)
