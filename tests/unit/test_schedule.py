"""The K/D schedule, sweeps, and the real-priority oracle."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.pipelines import dqn_loss, transitions
from torchrl_impper import ImpPERLoss, impper_state, make_replay_buffer, make_schedule, sweep_td_error
from torchrl_impper._torchrl_compat import sum_tree
from torchrl_impper.replay.schedule import SweepStopped


@pytest.fixture
def dqn_buffer():
    loss = ImpPERLoss(dqn_loss(0))
    data = transitions(150)
    rb = make_replay_buffer("impper", 200, batch_size=16, generator=torch.Generator().manual_seed(0))
    rb.extend(data)
    return rb, loss


def test_sweep_equals_one_batch_over_the_whole_memory(dqn_buffer):
    rb, loss = dqn_buffer
    chunked = sweep_td_error(rb, loss.td_error, batch_size=7)
    whole = loss.td_error(rb.storage[:].clone())
    assert chunked.shape == (150,)
    torch.testing.assert_close(chunked, whole)


def stored(rb) -> np.ndarray:
    """The sum-tree's stored priorities of the filled slots."""
    return np.asarray(sum_tree(rb.sampler)[np.arange(len(rb))])


@pytest.mark.parametrize(
    ("scheme", "options"),
    [
        ("impper", {"refit_every": 10, "predict_every": 4}),
        ("impper", {"refit_every": 10, "predict_every": 4, "sweep_fraction": 0.5}),
        ("oracle", {"refresh_every": 5}),
    ],
)
def test_a_sweep_given_up_for_a_stop_leaves_the_schedule_and_the_rng_as_before(dqn_buffer, scheme, options):
    """``stopped`` is asked before each of the sweep's batches; once it says yes the step raises
    SweepStopped with the step count, the subset generator, the global RNG (drawn from by the TD
    error, as SAC's is) and the stored priorities as they were before the step."""
    rb, loss = dqn_buffer
    batches = []

    def drawing_td_error(data):
        batches.append(len(data))
        torch.rand(1)
        return loss.td_error(data)

    schedule = make_schedule(scheme, rb, drawing_td_error, sweep_batch_size=32, **options)
    schedule.stopped = lambda: len(batches) == 2
    rng, priorities = torch.get_rng_state(), stored(rb)
    generator = schedule.generator.get_state() if scheme == "impper" else None
    with pytest.raises(SweepStopped, match=r"^64 of \d+ items swept$"):
        schedule.step()
    assert schedule.steps == 0 and torch.equal(torch.get_rng_state(), rng)
    if generator is not None:
        assert torch.equal(schedule.generator.get_state(), generator)
    np.testing.assert_array_equal(stored(rb), priorities)
    schedule.stopped = lambda: False
    assert schedule.step() is not None and schedule.steps == 1  # the step runs again, whole


def test_impper_schedule_sweeps_first_then_every_k_and_predicts_every_d(dqn_buffer, monkeypatch):
    rb, loss = dqn_buffer
    calls = []
    sampler = rb.sampler
    for name in ("refit", "predict"):
        original = getattr(sampler, name)
        monkeypatch.setattr(sampler, name, lambda *a, _n=name, _f=original: (calls.append(_n), _f(*a))[1])
    schedule = make_schedule("impper", rb, loss.td_error, refit_every=10, predict_every=4)
    swept = []
    for step in range(1, 21):
        before = len(calls)
        schedule.step()
        swept.append((step, calls[before:]))
    assert [s for s, c in swept if c == ["refit"]] == [1, 10, 20]
    assert [s for s, c in swept if c == ["predict"]] == [4, 8, 12, 16]
    assert all(c == [] for s, c in swept if s not in (1, 4, 8, 10, 12, 16, 20))


def test_first_sweep_gives_exact_sum_and_min_q(dqn_buffer):
    rb, loss = dqn_buffer
    schedule = make_schedule("impper", rb, loss.td_error, refit_every=100, predict_every=10)
    diagnostics = schedule.step()
    fresh = (loss.td_error(rb.storage[:].clone()).double() + 1e-8) ** 0.6
    assert diagnostics["exact_sum"] == pytest.approx(float(fresh.sum()), rel=1e-6)
    batch = rb.sample()
    state = impper_state(batch)
    assert float(state["predicted_sum"][0]) == pytest.approx(float(fresh.sum()), rel=1e-6)
    assert float(state["min_q"][0]) == pytest.approx(float(fresh.min() / fresh.sum()), rel=1e-6)


def test_oracle_refresh_writes_every_fresh_priority(dqn_buffer):
    _, loss = dqn_buffer
    rb = make_replay_buffer("oracle", 200, batch_size=16)
    rb.extend(transitions(150))
    schedule = make_schedule("oracle", rb, loss.td_error, refresh_every=3)
    out = schedule.step()
    assert out["refreshed_items"] == 150.0 and 0 < out["tv_distance"] < 1 and out["kl_real_stored"] > 0
    fresh = (loss.td_error(rb.storage[:].clone()) + 1e-8) ** 0.6
    stored = torch.as_tensor(rb.sampler._sum_tree[np.arange(150)])  # TorchRL's tree: no public read
    torch.testing.assert_close(stored, fresh, rtol=1e-5, atol=1e-7)
    assert [schedule.step() is not None for _ in range(5)] == [False, True, False, False, True]


def test_schedule_state_round_trip(dqn_buffer):
    rb, loss = dqn_buffer
    schedule = make_schedule("impper", rb, loss.td_error, refit_every=5, predict_every=2)
    for _ in range(7):
        schedule.step()
    again = make_schedule("impper", rb, loss.td_error, refit_every=5, predict_every=2)
    again.load_state_dict(schedule.state_dict())
    assert again.steps == 7
    assert make_schedule("per", rb, loss.td_error).step() is None
