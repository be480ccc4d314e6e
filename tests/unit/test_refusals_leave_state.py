"""A refused write changes nothing (issue #33, item 3).

Each refusal of the frame memory (``FrameStorage`` behind a ``TimestampWriter``, with the
Imp-PER sampler attached) is followed by valid writes, which must land where TorchRL's plain
components (``LazyTensorStorage`` + ``RoundRobinWriter``) put the same valid writes, with the same
contents; the whole state (the writer's cursor and clock, the storage, the sampler's trees and
timestamps) must equal that of a twin buffer that never saw the refused write. ``rb.add`` of
single transitions is compared with TorchRL's plain ``rb.add`` the same way. The samplers'
refusals (``update_priority`` with NaN, ...) are checked the same way: nothing changes, and the
next valid update gives the twin's state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, RoundRobinWriter, TensorDictReplayBuffer

from torchrl_impper import (
    FrameStorage,
    ImpPERSampler,
    TensorImpPERSampler,
    TimestampWriter,
    make_replay_buffer,
)
from torchrl_impper.replay import LaBERSampler

CAPACITY, BATCH, STACK = 16, 5, 4


def transitions(episodes: tuple[int, ...] = (13, 9, 18), seed: int = 0) -> TensorDict:
    """Episodes of ``CatFrames(4)``-stacked ``u / 255`` frames (``[4, 3, 3]`` stacks), one after
    the other, as an env with ``StepCounter`` hands them to the buffer."""
    generator = torch.Generator().manual_seed(seed)
    items = []
    for length in episodes:
        frames = torch.randint(0, 256, (length + 1, 1, 3, 3), dtype=torch.uint8, generator=generator)

        def stack(t, frames=frames):
            return torch.cat([frames[max(s, 0)] for s in range(t - STACK + 1, t + 1)]).div(255)

        done = torch.zeros(length, 1, dtype=torch.bool)
        done[-1] = True
        items.append(
            TensorDict(
                pixels=torch.stack([stack(t) for t in range(length)]),
                action=torch.randint(0, 3, (length,), generator=generator),
                step_count=torch.arange(length),
                next=TensorDict(
                    pixels=torch.stack([stack(t + 1) for t in range(length)]),
                    reward=torch.rand(length, 1, generator=generator),
                    done=done,
                    batch_size=[length],
                ),
                batch_size=[length],
            )
        )
    return torch.cat(items)


DATA = transitions()
BATCHES = DATA.split(BATCH)  # 8 batches of 5: 40 writes into 16 slots, wrapping twice


def frame_memory() -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=FrameStorage(CAPACITY),
        sampler=ImpPERSampler(CAPACITY, alpha=0.6, beta=0.4),
        writer=TimestampWriter(),
        batch_size=4,
    )


def plain() -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(CAPACITY), writer=RoundRobinWriter(), batch_size=4
    )


def state(rb: TensorDictReplayBuffer) -> dict:
    return {
        "len": len(rb),
        "writer": rb.writer.state_dict(),
        "storage": rb.storage.state_dict(),
        "sampler": rb.sampler.state_dict(),
    }


def assert_same(want, got, where: str = "state") -> None:
    """Recursive equality of states: tensors and arrays bit for bit, NaN equal to NaN."""
    if isinstance(want, dict):
        assert set(want) == set(got), f"{where}: keys {sorted(map(str, want))} != {sorted(map(str, got))}"
        for key in want:
            assert_same(want[key], got[key], f"{where}[{key!r}]")
    elif isinstance(want, list | tuple):
        assert len(want) == len(got), where
        for i, (a, b) in enumerate(zip(want, got, strict=True)):
            assert_same(a, b, f"{where}[{i}]")
    elif isinstance(want, torch.Tensor | TensorDict):
        assert type(want) is type(got) and want.shape == got.shape, where
        if isinstance(want, TensorDict):
            assert_same(want.to_dict(), got.to_dict(), where)
        else:
            assert (
                want.dtype == got.dtype
                and torch.equal(want, got)
                or (want.is_floating_point() and torch.equal(want.nan_to_num(7.0), got.nan_to_num(7.0)))
            ), where
    elif isinstance(want, np.ndarray):
        np.testing.assert_array_equal(want, got, err_msg=where)
    elif "SegmentTree" in type(want).__name__:  # TorchRL's sum and min trees: every leaf
        assert type(want) is type(got) and want.size == got.size, where
        np.testing.assert_array_equal(want[np.arange(want.size)], got[np.arange(got.size)], err_msg=where)
    elif isinstance(want, float) and math.isnan(want):
        assert isinstance(got, float) and math.isnan(got), where
    else:
        assert want == got, f"{where}: {want!r} != {got!r}"


def assert_same_items(memory: TensorDictReplayBuffer, reference: TensorDictReplayBuffer) -> None:
    index = torch.arange(len(reference))
    assert len(memory) == len(reference)
    want, got = reference.storage.get(index), memory.storage.get(index)
    for key in ("pixels", ("next", "pixels"), "action", "step_count", ("next", "reward"), ("next", "done")):
        assert torch.equal(got[key], want[key]), key


def nan_at(key, item=-1):
    def spoil(batch):
        batch[key][item, 0, 0, 0] = math.nan  # the last item: nothing before it may be written
        return batch

    return spoil


def setting(key, value):
    def spoil(batch):
        batch[key] = value(batch[key])
        return batch

    return spoil


def off(delta):
    return setting("pixels", lambda x: x.clone().index_put_((torch.tensor([2]),), x[2] + delta))


# the frame memory's refusals: (id, spoil, error, message)
REFUSALS = [
    (
        "nan",
        nan_at("pixels"),
        ValueError,
        r"'pixels' \(torch.float32\) holds values \(such as nan\).*QuantizeFrames",
    ),
    ("nan_next", nan_at(("next", "pixels")), ValueError, r"\('next', 'pixels'\).*such as nan"),
    (
        "inf",
        setting("pixels", lambda x: x.index_fill(0, torch.tensor([4]), math.inf)),
        ValueError,
        "such as inf",
    ),
    ("minus_inf", setting(("next", "pixels"), lambda x: -x.exp()), ValueError, r"such as -"),
    ("not_a_level", off(1e-3), ValueError, r"not u / 255 for integers u in \[0, 255\]"),
    ("above_255", off(1.0), ValueError, r"not u / 255"),
    ("negative", setting("pixels", lambda x: x - 1 / 255), ValueError, r"not u / 255"),
    (
        "uint8_stack",
        setting("pixels", lambda x: x.mul(255).to(torch.uint8)),
        ValueError,
        r"torch.uint8.*not u / 255",
    ),
    (
        "three_frames",
        setting("pixels", lambda x: x[:, :3]),
        ValueError,
        r"shape \(5, 3, 3, 3\).*frames_per_stack=4",
    ),
    ("flat_stack", setting("pixels", lambda x: x.flatten(1)), ValueError, r"shape \(5, 36\) is not a stack"),
    ("no_step_count", lambda b: b.exclude("step_count"), KeyError, r"needs 'step_count'.*StepCounter"),
    ("no_next_pixels", lambda b: b.exclude(("next", "pixels")), KeyError, r"needs \('next', 'pixels'\)"),
    ("negative_step", setting("step_count", lambda x: x - 100), ValueError, r"'step_count' must be >= 0"),
    (
        "steps_ahead_0",
        lambda b: b.set("steps_to_next_obs", torch.zeros(5, 1)),
        ValueError,
        r"in \[1, n_steps=1\]",
    ),
    ("too_many", lambda b: torch.cat([b] * 4), ValueError, r"one write of 20 items exceeds max_size=16"),
    (
        "reward_dtype",
        setting(("next", "reward"), lambda x: x.double()),
        ValueError,
        r"'reward'.*torch.float64.*torch.float32",
    ),
    (
        "reward_shape",
        setting(("next", "reward"), lambda x: x.expand(5, 3)),
        ValueError,
        r"item shape \(3,\).*\(1,\)",
    ),
]


@pytest.mark.parametrize(
    ("spoil", "error", "message"), [pytest.param(*case[1:], id=case[0]) for case in REFUSALS]
)
@pytest.mark.parametrize("refused_at", [3, 5], ids=["before_the_wrap", "after_the_wrap"])
def test_a_refused_write_changes_nothing_and_the_next_lands_where_torchrl_puts_it(
    spoil, error, message, refused_at
):
    memory, twin, reference = frame_memory(), frame_memory(), plain()
    for batch in BATCHES[:refused_at]:
        memory.extend(batch.clone()), twin.extend(batch.clone()), reference.extend(batch.clone())
    before = state(memory)
    with pytest.raises(error, match=message):
        memory.extend(spoil(BATCHES[refused_at].clone()))
    assert_same(before, state(memory))
    for batch in BATCHES[refused_at:]:
        index = memory.extend(batch.clone())
        assert torch.equal(index, reference.extend(batch.clone()))
        twin.extend(batch.clone())
        assert_same_items(memory, reference)
    assert_same(state(twin), state(memory))
    assert memory.writer.clock == reference.writer.state_dict()["_write_count"] == len(DATA)


def test_the_first_write_refused_leaves_an_empty_memory():
    memory, reference = frame_memory(), plain()
    with pytest.raises(ValueError, match="such as nan"):
        memory.extend(nan_at("pixels")(BATCHES[0].clone()))
    assert_same(state(frame_memory()), state(memory))
    for batch in BATCHES:
        assert torch.equal(memory.extend(batch.clone()), reference.extend(batch.clone()))
    assert_same_items(memory, reference)


def test_rb_add_writes_one_transition_where_torchrl_does():
    memory, reference, twin = frame_memory(), plain(), frame_memory()
    twin.extend(DATA[:CAPACITY].clone()), twin.extend(DATA[CAPACITY : 2 * CAPACITY].clone())
    for item in DATA[: 2 * CAPACITY].unbind(0):  # wraps once
        assert memory.add(item.clone()) == reference.add(item.clone())
        assert_same_items(memory, reference)
    assert_same(state(twin)["storage"], state(memory)["storage"])
    assert memory.storage.get(torch.arange(CAPACITY))["timestamp"].tolist() == list(range(17, 33))


def test_a_refused_rb_add_changes_nothing():
    memory, reference = frame_memory(), plain()
    memory.extend(DATA[:7].clone()), reference.extend(DATA[:7].clone())
    before = state(memory)
    bad = DATA[7].clone()
    bad["pixels"][0, 0, 0] = 2.0
    with pytest.raises(ValueError, match=r"such as 2.0"):
        memory.add(bad)
    assert_same(before, state(memory))
    for item in DATA[7:20].unbind(0):
        assert memory.add(item.clone()) == reference.add(item.clone())
    assert_same_items(memory, reference)


def test_a_plain_lazy_storage_refusal_puts_the_timestamp_writer_back():
    """TorchRL's own storage refuses a key of another shape after its length moved; the writer's
    cursor and clock are put back, so the next valid write lands round-robin."""
    memory = TensorDictReplayBuffer(storage=LazyTensorStorage(CAPACITY), writer=TimestampWriter())
    reference = plain()
    memory.extend(DATA[:5].clone()), reference.extend(DATA[:5].clone())
    writer = memory.writer.state_dict()
    with pytest.raises(RuntimeError, match="shape mismatch"):
        memory.extend(setting(("next", "reward"), lambda x: x.expand(5, 3))(DATA[5:10].clone()))
    assert memory.writer.state_dict() == writer and memory.writer.clock == 5
    assert torch.equal(memory.extend(DATA[5:10].clone()), reference.extend(DATA[5:10].clone()))
    assert memory.writer.clock == 10


# --------------------------------------------------------------------- the samplers' refusals
def filled(scheme: str) -> TensorDictReplayBuffer:
    generator = torch.Generator().manual_seed(0)
    if scheme == "impper_tensor_tree":  # the trainer's Imp-PER sampler inside the compiled step
        sampler = TensorImpPERSampler(CAPACITY, alpha=0.6, beta=0.4)
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(CAPACITY),
            sampler=sampler,
            writer=TimestampWriter(),
            batch_size=4,
            generator=generator,
        )
    else:
        rb = make_replay_buffer(scheme, CAPACITY, batch_size=4, generator=generator)
    rb.extend(TensorDict(obs=torch.arange(36.0).view(12, 3), batch_size=[12]))
    rb.update_priority(torch.arange(12), torch.linspace(0.1, 2.0, 12))
    return rb


PRIORITY_REFUSALS = [
    ("nan", torch.arange(3), torch.tensor([0.5, math.nan, 0.2]), "got nan"),
    ("inf", torch.arange(3), torch.tensor([0.5, math.inf, 0.2]), "got inf"),
    ("negative", torch.arange(3), torch.tensor([0.5, -1.0, 0.2]), "got -1.0"),
    ("lengths", torch.arange(3), torch.rand(4), "4 elements for 3 indices"),
    ("out_of_range", torch.tensor([0, 12]), torch.rand(2), "index 12 is out of range"),
    ("float_index", torch.tensor([0.0, 1.0]), torch.rand(2), "integer tensor"),
]


@pytest.mark.parametrize("scheme", ["impper", "impper_sn", "impper_tensor_tree"])
@pytest.mark.parametrize(
    ("index", "priority", "message"), [pytest.param(*case[1:], id=case[0]) for case in PRIORITY_REFUSALS]
)
def test_a_refused_priority_update_changes_nothing_and_the_next_gives_the_twins_state(
    scheme, index, priority, message
):
    rb, twin = filled(scheme), filled(scheme)
    before = state(rb)
    with pytest.raises(ValueError, match=message):
        rb.update_priority(index, priority)
    assert_same(before, state(rb))
    for buffer in (rb, twin):
        buffer.update_priority(torch.tensor([1, 4, 7]), torch.tensor([3.0, 0.25, 1.5]))
        buffer.extend(TensorDict(obs=torch.ones(6, 3), batch_size=[6]))  # wraps: slots 12..15, 0, 1
    assert_same(state(twin), state(rb))
    assert torch.equal(rb.sample()["index"], twin.sample()["index"])


@pytest.mark.parametrize("scheme", ["per", "oracle"])
@pytest.mark.parametrize(
    ("index", "priority", "message"), [pytest.param(*case[1:], id=case[0]) for case in PRIORITY_REFUSALS]
)
def test_the_torchrl_prioritized_schemes_refuse_bad_priorities_and_the_next_update_lands(
    scheme, index, priority, message
):
    """TorchRL's PrioritizedSampler alone writes a NaN into its sum-tree; CheckedPrioritizedSampler
    refuses it, leaves the trees as they were, and the next valid update gives plain TorchRL's."""
    rb = filled(scheme)
    before = state(rb)
    with pytest.raises(ValueError, match=message):
        rb.update_priority(index, priority)
    assert_same(before, state(rb))
    plain = TensorDictReplayBuffer(
        storage=LazyTensorStorage(CAPACITY),
        sampler=PrioritizedSampler(CAPACITY, alpha=0.6, beta=0.4, eps=rb.sampler._eps),
        batch_size=4,
    )
    plain.extend(TensorDict(obs=torch.arange(36.0).view(12, 3), batch_size=[12]))
    for buffer in (rb, plain):
        buffer.update_priority(torch.arange(12), torch.linspace(0.1, 2.0, 12))
        buffer.update_priority(torch.tensor([2, 5]), torch.tensor([3.0, 0.0]))
    slots = np.arange(12)
    assert np.array_equal(rb.sampler._sum_tree[slots], plain.sampler._sum_tree[slots])
    assert np.array_equal(rb.sampler._min_tree[slots], plain.sampler._min_tree[slots])


def test_torchrl_alone_takes_a_nan_priority():
    """Why the checked sampler exists: TorchRL 0.14's PrioritizedSampler writes NaN silently (if
    this starts failing, TorchRL checks by itself and the subclass can go)."""
    plain = PrioritizedSampler(CAPACITY, alpha=0.6, beta=0.4)
    plain.update_priority(torch.arange(3), torch.tensor([0.5, math.nan, 0.2]))
    assert math.isnan(plain._sum_tree.query(0, CAPACITY))


@pytest.mark.parametrize("bad", [math.nan, -1.0], ids=["nan", "negative"])
def test_a_refused_laber_draw_leaves_the_generator_as_it_was(bad):
    generator = torch.Generator().manual_seed(0)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(CAPACITY),
        sampler=LaBERSampler(4, priority_fn=lambda slots: torch.full(slots.shape, bad)),
        writer=TimestampWriter(),
        batch_size=4,
        generator=generator,
    )
    rb.extend(TensorDict(obs=torch.randn(12, 3), batch_size=[12]))
    before = generator.get_state()
    with pytest.raises(ValueError, match="negative or non-finite"):
        rb.sample()
    assert torch.equal(before, generator.get_state())
