"""Property tests: timestamps and running sums equal a brute-force recomputation after every op."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from torchrl_impper import GatherStorage, make_replay_buffer

CAPACITY = 7

ops = st.lists(
    st.one_of(
        st.tuples(st.just("extend"), st.integers(1, 2 * CAPACITY + 3)),
        st.tuples(st.just("add"), st.just(0)),
        st.tuples(st.just("update"), st.integers(1, 12)),
        st.tuples(st.just("sample"), st.integers(1, 9)),
        st.tuples(st.just("empty"), st.just(0)),
        st.tuples(st.just("state_dict"), st.just(0)),
        st.tuples(st.just("dumps"), st.just(0)),
    ),
    min_size=1,
    max_size=25,
)


class Reference:
    """The obvious model: a dict slot -> (inserted, last_write), recomputed sums."""

    def __init__(self) -> None:
        self.slots: dict[int, list[int]] = {}
        self.clock = 0
        self.cursor = 0

    def write(self, count: int) -> None:
        for _ in range(count):
            self.clock += 1
            self.slots[self.cursor] = [self.clock, self.clock]
            self.cursor = (self.cursor + 1) % CAPACITY

    def touch(self, index: list[int]) -> None:
        for i in index:
            self.slots[i][1] = self.clock


def assert_matches(rb, ref: Reference) -> None:
    ts = rb.sampler.timestamps
    size = len(rb)
    assert ts.size == size == len(ref.slots)
    assert ts.clock == rb.writer.clock == ref.clock
    inserted = np.array([ref.slots[i][0] for i in range(size)], dtype=np.int64)
    last = np.array([ref.slots[i][1] for i in range(size)], dtype=np.int64)
    np.testing.assert_array_equal(ts.inserted[:size], inserted)
    np.testing.assert_array_equal(ts.last_write[:size], last)
    assert ts.inserted_sum == int(inserted.sum())
    assert ts.last_write_sum == int(last.sum())
    if size:
        # the writer's stamps in the storage are the sampler's insertion mirror
        np.testing.assert_array_equal(rb.storage[:size]["timestamp"].numpy(), inserted)
        assert rb.sampler.feature_sum() == float(last.sum())


def new_buffer(seed: int = 0):
    return make_replay_buffer("impper", CAPACITY, batch_size=4, generator=torch.Generator().manual_seed(seed))


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=ops, seed=st.integers(0, 2**16))
def test_running_sums_match_brute_force(ops, seed, tmp_path_factory):
    rng = np.random.default_rng(seed)
    rb, ref = new_buffer(seed), Reference()
    for op, arg in ops:
        if op == "extend":
            rb.extend(TensorDict(obs=torch.randn(arg, 2), batch_size=[arg]))
            ref.write(arg)
        elif op == "add":
            rb.add(TensorDict(obs=torch.randn(2), batch_size=[]))
            ref.write(1)
            ref.touch([(ref.cursor - 1) % CAPACITY])  # TorchRL's add re-writes the priority
        elif op == "update" and len(rb):
            index = rng.integers(0, len(rb), size=arg)  # duplicates on purpose
            rb.update_priority(torch.as_tensor(index), torch.as_tensor(rng.random(arg)))
            ref.touch(index.tolist())
        elif op == "sample" and len(rb):
            batch = rb.sample()
            batch["td_error"] = torch.rand(4)
            rb.update_tensordict_priority(batch)
            ref.touch(batch["index"].tolist())
        elif op == "empty":
            rb.empty()
            ref = Reference()
        elif op == "state_dict":
            restored = new_buffer()
            restored.load_state_dict(rb.state_dict())
            rb = restored
        elif op == "dumps" and len(rb):  # TorchRL cannot dump an empty storage
            path = tmp_path_factory.mktemp("rb")
            rb.dumps(path)
            restored = new_buffer()
            restored.loads(path)
            rb = restored
        assert_matches(rb, ref)


def test_extend_larger_than_capacity_keeps_last_writes():
    rb = new_buffer()
    rb.extend(TensorDict(obs=torch.zeros(3 * CAPACITY + 2, 1), batch_size=[3 * CAPACITY + 2]))
    ts = rb.sampler.timestamps
    expected = rb.storage[:]["timestamp"].numpy()
    np.testing.assert_array_equal(ts.inserted, expected)
    assert sorted(expected.tolist()) == list(range(2 * CAPACITY + 3, 3 * CAPACITY + 3))
    assert ts.inserted_sum == int(expected.sum())


def test_collector_writing_straight_into_the_buffer_is_stamped():
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv

    rb = make_replay_buffer("impper", 50, batch_size=4)
    env = GymEnv("CartPole-v1")
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=10, total_frames=30, replay_buffer=rb)
    for _ in collector:
        pass
    collector.shutdown()
    assert rb.writer.clock == rb.sampler.clock == 30
    assert rb.storage[:]["timestamp"].tolist() == list(range(1, 31))


def test_a_batch_of_several_envs_is_stamped_in_time_order():
    """A [n_envs, T] collector batch from a SerialEnv: frame t of every env before frame t + 1."""
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv, SerialEnv, StepCounter, TransformedEnv

    env = TransformedEnv(SerialEnv(3, lambda: GymEnv("CartPole-v1")), StepCounter())
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=12, total_frames=24)
    rb = make_replay_buffer(  # every entry kept: step_count shows the order
        "impper", 50, batch_size=4, storage=GatherStorage(50), generator=torch.Generator().manual_seed(0)
    )
    for data in collector:
        assert data.batch_size == (3, 4)
        index = rb.extend(data)
        assert index.shape == (3, 4)
        stored = rb.storage[index.reshape(-1)]
        assert (stored["observation"] == data["observation"].reshape(-1, 4)).all()
    collector.shutdown()
    stamps = rb.storage[:]["timestamp"].reshape(8, 3)  # 8 time steps x 3 envs
    assert stamps.reshape(-1).tolist() == list(range(1, 25))
    steps = rb.storage[:]["step_count"].reshape(8, 3)
    assert ((steps[1:] == steps[:-1] + 1) | (steps[1:] == 1)).all()  # row t holds every env's frame t
    assert rb.sampler.timestamps.stamp_sum("insertion") == sum(range(1, 25))
    rb.update_tensordict_priority(rb.sample().set("td_error", torch.rand(4)))
