"""Rank-based PER and rank-based Imp-PER, against their definitions (Schaul et al., 2016, sec. 3.3).

Every reference is computed here from the definition: ranks from a sort of the |td| the test
wrote (rank 1 the largest, ties by slot), P(i) = rank(i)^-alpha / sum_k k^-alpha, the PER weight
(P / min P)^-beta, and q_j = rank_fresh(j)^-alpha / Z_N with the fresh ranks from a full sort.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import chisquare
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.pipelines import dqn_loss, transitions
from torchrl_impper import (
    ImpPERLoss,
    ImpPERSchedule,
    RankBasedSampler,
    RankImpPERSampler,
    make_replay_buffer,
    sweep_td_error,
)
from torchrl_impper.replay.rank_impper import sketch_ranks, survival_sketch


def exact_ranks(errors: np.ndarray) -> np.ndarray:
    """rank 1 = the largest error; equal errors ranked by slot, the lower first."""
    ranks = np.empty(errors.size, dtype=np.int64)
    for place, slot in enumerate(sorted(range(errors.size), key=lambda i: (-errors[i], i)), start=1):
        ranks[slot] = place
    return ranks


def rank_law(ranks: np.ndarray, alpha: float) -> np.ndarray:
    weights = ranks.astype(np.float64) ** -alpha
    return weights / weights.sum()


def buffer(sampler, data, batch_size: int = 32, seed: int = 0) -> TensorDictReplayBuffer:
    """A buffer over ``data`` (an int ``n``: observations ``0..n-1``)."""
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(sampler.max_size),
        sampler=sampler,
        batch_size=batch_size,
        generator=torch.Generator().manual_seed(seed),
    )
    if isinstance(data, int):
        data = TensorDict(obs=torch.arange(float(data)).unsqueeze(-1), batch_size=[data])
    rb.extend(data)
    return rb


def filled(n: int = 50, alpha: float = 0.7, beta: float = 0.5, seed: int = 0, cls=RankBasedSampler, **kw):
    rb = buffer(cls(100, alpha=alpha, beta=beta, **kw), n, seed=seed)
    errors = np.random.default_rng(seed).exponential(size=n)
    rb.update_priority(torch.arange(n), torch.from_numpy(errors))
    rb.sampler.resort()
    return rb, errors


def test_the_draws_follow_the_rank_law_after_a_sort():
    alpha, n, batches = 0.7, 50, 3000
    rb, errors = filled(n, alpha)
    law = rank_law(exact_ranks(errors), alpha)
    counts = np.zeros(n)
    for _ in range(batches):
        batch = rb.sample()
        slots = batch["index"].numpy()
        np.testing.assert_allclose(batch["stored_probability"].numpy(), law[slots], rtol=1e-12)
        np.add.at(counts, slots, 1)
    # stratified draws vary less than independent ones, so the test is conservative
    assert chisquare(counts, law * counts.sum()).pvalue > 1e-3
    assert rb.sampler.stored_sum == pytest.approx(np.sum(np.arange(1, n + 1.0) ** -alpha), rel=1e-12)


def test_one_draw_per_segment_of_equal_mass():
    """Draw s of a batch of B has its rank's mass interval, in rank order, meet [s/B, (s+1)/B]."""
    rb, errors = filled(50, 0.7)
    ranks = exact_ranks(errors)
    mass = np.arange(1, 51.0) ** -0.7
    mass /= mass.sum()  # by rank
    before = np.concatenate([[0.0], np.cumsum(mass)])  # the mass of the ranks above each
    for _ in range(20):
        drawn = ranks[rb.sample()["index"].numpy()]
        s = np.arange(32)
        assert np.all(before[drawn - 1] <= (s + 1) / 32 + 1e-12)
        assert np.all(before[drawn] >= s / 32 - 1e-12)


def test_the_per_weight_is_the_definition():
    alpha, beta = 0.7, 0.5
    rb, errors = filled(50, alpha, beta)
    law = rank_law(exact_ranks(errors), alpha)
    batch = rb.sample()
    expected = (law[batch["index"].numpy()] / law.min()) ** -beta
    np.testing.assert_allclose(batch["priority_weight"].numpy(), expected, rtol=1e-12)


def test_between_sorts_an_update_ranks_against_the_last_sort_and_new_items_rank_first():
    alpha = 0.7
    rb, errors = filled(50, alpha, resort_after=10.0)  # no re-sort for 500 writes
    rb.update_priority(torch.tensor([3, 7]), torch.tensor([errors.max() + 1.0, 0.0]))
    _ = rb.extend(TensorDict(obs=torch.zeros(2, 1), batch_size=[2]))  # slots 50, 51
    expected = exact_ranks(errors)
    expected[3] = 1  # above every error of the sort
    expected[7] = 1 + np.sum(errors > 0.0)  # below every one
    expected = np.append(expected, [1, 1])
    np.testing.assert_array_equal(rb.sampler.ranks(), expected)
    law = rank_law(expected, alpha)
    batch = rb.sample()
    np.testing.assert_allclose(batch["stored_probability"].numpy(), law[batch["index"].numpy()], rtol=1e-12)


def test_a_sort_ranks_ties_zeros_and_negative_zero_by_slot():
    """The re-sort (a sort of the priorities' bits) against the definition: many equal errors, 0.0
    and -0.0 (equal to 0.0), tiny and huge ones."""
    errors = np.random.default_rng(3).choice([0.0, -0.0, 5e-324, 0.25, 0.5, 1.0, 1e300], size=80)
    rb = buffer(RankBasedSampler(100, alpha=0.7, beta=0.5), 80)
    rb.update_priority(torch.arange(80), torch.from_numpy(errors))
    rb.sampler.resort()
    np.testing.assert_array_equal(rb.sampler.ranks(), exact_ranks(errors))


def test_writes_as_many_as_the_memory_resort_it():
    rb, errors = filled(50, 0.7)
    fresh = np.random.default_rng(1).exponential(size=50)
    for start in range(0, 50, 10):  # 50 writes in five updates: the fifth re-sorts
        rb.update_priority(torch.arange(start, start + 10), torch.from_numpy(fresh[start : start + 10]))
        resorted = np.array_equal(rb.sampler.ranks(), exact_ranks(fresh))
        assert resorted == (start == 40)


@pytest.mark.parametrize(
    "index, priority",
    [
        (torch.tensor([0, 1]), torch.tensor([1.0, float("nan")])),
        (torch.tensor([0, 1]), torch.tensor([1.0, -1.0])),
        (torch.tensor([0, 1]), torch.tensor([1.0, float("inf")])),
        (torch.tensor([0, 50]), torch.tensor([1.0, 2.0])),  # slot 50 is not written
        (torch.tensor([0.0, 1.0]), torch.tensor([1.0, 2.0])),
        (torch.tensor([0, 1, 2]), torch.tensor([1.0, 2.0])),
    ],
)
def test_a_refused_update_changes_nothing(index, priority):
    rb, _ = filled(50, 0.7, cls=RankImpPERSampler)
    before = rb.sampler.state_dict()["rank"]
    with pytest.raises(ValueError):
        rb.update_priority(index, priority)
    after = rb.sampler.state_dict()["rank"]
    assert before.keys() == after.keys()
    for key in before.keys() - {"rng"}:
        np.testing.assert_equal(after[key], before[key], err_msg=key)
    assert rb.sampler.stored_sum == pytest.approx(np.sum(np.arange(1, 51.0) ** -0.7), rel=1e-12)
    rb.update_priority(torch.tensor([0, 1]), torch.tensor([1.0, 2.0]))  # the next valid call works


@pytest.mark.parametrize(
    "options",
    [
        {"alpha": float("nan")},
        {"alpha": -0.1},
        {"beta": 1.5},
        {"beta": float("nan")},
        {"eps": 0.0},
        {"resort_after": 0.0},
        {"resort_after": float("inf")},
        {"max_capacity": 0},
    ],
)
def test_bad_arguments_are_refused_by_name(options):
    arguments = {"max_capacity": 10, "alpha": 0.7, "beta": 0.5} | options
    name = next(iter(options))
    with pytest.raises(ValueError, match=name):
        RankBasedSampler(**arguments)


def test_sketch_size_is_checked():
    with pytest.raises(ValueError, match="sketch_size"):
        RankImpPERSampler(10, alpha=0.7, beta=0.5, sketch_size=1)


@pytest.mark.parametrize("cls", [RankBasedSampler, RankImpPERSampler])
@pytest.mark.parametrize("route", ["state_dict", "dumps"])
def test_exact_resume(cls, route, tmp_path):
    rb, _ = filled(50, 0.7, cls=cls, resort_after=3.0)
    rb.update_priority(torch.arange(5), torch.rand(5))  # ranked against the sort, not re-sorted
    if cls is RankImpPERSampler:
        rb.sampler.refit(torch.rand(50))
    other = buffer(cls(100, alpha=0.7, beta=0.5, resort_after=3.0), 50, seed=0)
    if route == "state_dict":
        other.sampler.load_state_dict(rb.sampler.state_dict())
    else:
        rb.sampler.dumps(tmp_path)
        other.sampler.loads(tmp_path)  # the generator's state too
    for _ in range(3):
        mine, theirs = rb.sample(), other.sample()
        assert (mine == theirs).all()
        for buf in (rb, other):
            buf.update_priority(mine["index"], mine["obs"].reshape(-1) % 7)
    np.testing.assert_array_equal(rb.sampler.ranks(), other.sampler.ranks())


@pytest.mark.parametrize("cls", [RankBasedSampler, RankImpPERSampler])
def test_a_resume_draws_with_the_checkpoints_alpha(cls):
    """alpha changed during the run (0.7 -> 0.4), the resuming sampler built with the config's 0.7:
    it draws with the checkpoint's alpha, P(i) = rank(i)^-0.4 / sum_k rank(k)^-0.4."""
    rb, _ = filled(50, 0.7, cls=cls)
    rb.sampler.alpha = 0.4
    other = buffer(cls(100, alpha=0.7, beta=0.5), 50)
    other.sampler.load_state_dict(rb.sampler.state_dict())
    law = rank_law(other.sampler.ranks(), 0.4)
    batch = other.sample()
    np.testing.assert_allclose(batch["stored_probability"].numpy(), law[batch["index"].numpy()], rtol=1e-12)


def test_a_checkpoint_of_another_capacity_is_refused():
    rb, _ = filled(50, 0.7)
    other = RankBasedSampler(60, alpha=0.7, beta=0.5)
    with pytest.raises(ValueError, match="capacity"):
        other.load_state_dict(rb.sampler.state_dict())


def test_survival_sketch_and_its_ranks_are_exact_with_a_point_per_item():
    errors = np.random.default_rng(0).exponential(size=40)
    values, above = survival_sketch(errors, 40)
    sketch = torch.from_numpy(np.stack([values, 1 + 40 * above]))
    estimated = sketch_ranks(torch.from_numpy(errors), sketch)
    np.testing.assert_allclose(estimated.numpy(), exact_ranks(errors), rtol=1e-12)


def trained_memory(n: int = 600, steps: int = 150):
    """A real DDQN CartPole memory under rank-based PER: ``steps`` gradient steps with their
    priority updates."""
    data = transitions(n)
    loss = ImpPERLoss(dqn_loss(), correction="impper_rank")
    sampler = RankImpPERSampler(n, alpha=0.7, beta=0.5, sketch_size=128)
    rb = buffer(sampler, data)
    optimiser = torch.optim.Adam(loss.parameters(), lr=1e-3)
    schedule = ImpPERSchedule(rb, loss.td_error, refit_every=50, predict_every=10, sweep_batch_size=256)
    for _ in range(steps):
        schedule.step()
        batch = rb.sample()
        out = loss(batch)
        optimiser.zero_grad()
        out["loss"].backward()
        optimiser.step()
        rb.update_tensordict_priority(batch)
    return rb, loss


def test_the_sketch_ranks_a_real_memory_within_its_grid():
    """With the sketch of the current fresh errors, each item's estimated rank lies within the
    grid places that bracket its exact rank (the sketch's only error is its interpolation)."""
    rb, loss = trained_memory()
    fresh = sweep_td_error(rb, loss.td_error).double().numpy()
    n = fresh.size
    rb.sampler.refit(torch.from_numpy(fresh))
    estimated = sketch_ranks(torch.from_numpy(fresh), rb.sampler.sketch()).numpy()
    exact = exact_ranks(fresh)
    places = np.unique(np.rint(np.geomspace(1, n, 128)).astype(np.int64))
    upper = places[np.minimum(np.searchsorted(places, exact), places.size - 1)]
    lower = places[np.maximum(np.searchsorted(places, exact, side="right") - 1, 0)]
    assert np.all(estimated >= lower - 1e-9) and np.all(estimated <= upper + 1e-9)
    assert np.median(np.abs(estimated / exact - 1)) < 0.05


def test_the_loss_weights_are_the_definition_with_exact_ranks():
    """sketch_size >= N: the estimated ranks are the exact fresh ranks, so u = w v follows from
    q_j = rank_fresh(j)^-alpha / Z_N, w = clip(q/p, 0, sqrt(B)), v = (q / min_q)^-beta."""
    n, alpha, beta, batch_size = 300, 0.7, 0.5, 32
    data = transitions(n, seed=1)
    loss = ImpPERLoss(dqn_loss(), correction="impper_rank")
    rb = buffer(RankImpPERSampler(n, alpha=alpha, beta=beta, sketch_size=n), data)
    rb.update_priority(torch.arange(n), torch.rand(n))  # stale priorities
    fresh = sweep_td_error(rb, loss.td_error).double().numpy()
    rb.sampler.refit(torch.from_numpy(fresh))
    batch = rb.sample()
    out = loss(batch)
    slots = batch["index"].numpy()
    z = np.sum(np.arange(1, n + 1.0) ** -alpha)
    q = exact_ranks(fresh)[slots] ** -alpha / z
    p = batch["stored_probability"].numpy()
    w = np.clip(q / p, 0, np.sqrt(batch_size))
    v = (q / (n**-alpha / z)) ** -beta
    assert float(out["w_mean"]) == pytest.approx(w.mean(), rel=1e-5)
    assert float(out["v_mean"]) == pytest.approx(v.mean(), rel=1e-5)
    assert float(out["weight_mean"]) == pytest.approx((w * v).mean(), rel=1e-5)


def test_the_schemes_build_and_the_oracle_resorts():
    rb = make_replay_buffer("oracle_rank", 200, batch_size=16)
    rb.extend(TensorDict(obs=torch.randn(100, 3), batch_size=[100]))
    fresh = torch.rand(100)
    from torchrl_impper import make_schedule

    schedule = make_schedule("oracle_rank", rb, lambda batch: fresh[batch["index"]], refresh_every=5)
    schedule.sweep = lambda index=None: fresh  # the sweep's result, without a network
    out = schedule.step()
    np.testing.assert_array_equal(rb.sampler.ranks(), exact_ranks(fresh.double().numpy()))
    assert set(out) >= {"tv_distance", "rank_correlation"}
    assert type(make_replay_buffer("per_rank", 10, batch_size=2).sampler) is RankBasedSampler
