"""Rank-based LaBER: the two-stage law against its definition, unbiased weights at beta = 1, the
candidates' refresh, refusals that change nothing, checkpoints."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_impper import LaBERSchedule, RankLaBERSampler


def memory(stored, fresh, *, factor=2, batch_size=1, alpha=0.7, beta=0.5, write=False, seed=0):
    """A buffer of ``len(stored)`` items whose stored |d| is ``stored`` (ranked by a re-sort) and
    whose fresh |d| (what ``priority_fn`` answers) is ``fresh``; ``asked`` records each call."""
    n = len(stored)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(n),
        sampler=RankLaBERSampler(n, alpha, beta, factor=factor, write_candidates=write),
        batch_size=batch_size,
        generator=torch.Generator().manual_seed(seed),
    )
    fresh = torch.as_tensor(fresh, dtype=torch.float64)
    rb.extend(TensorDict(fresh=fresh, x=torch.randn(n, dtype=torch.float64), batch_size=[n]))
    rb.update_priority(torch.arange(n), torch.as_tensor(stored, dtype=torch.float64))
    rb.sampler.resort()
    asked = []

    def priority_fn(index):
        asked.append(index.clone())
        return rb.storage.get(index)["fresh"]

    rb.sampler.priority_fn = priority_fn
    return rb, asked


def rank_law(errors, alpha):
    """rank(i)^-alpha / Z_N, rank 1 the largest |d| (ties: the lower slot first)."""
    rank = np.empty(len(errors))
    rank[np.argsort(-np.asarray(errors), kind="stable")] = np.arange(1, len(errors) + 1)
    weight = rank**-alpha
    return weight / weight.sum(), rank


def segment_laws(stored, alpha, segments):
    """P(segment k's draw is slot i): the stratified draw takes mass uniformly in
    [k R / M, (k + 1) R / M) and the slot whose interval of the cumulative rank weights holds it."""
    p, rank = rank_law(stored, alpha)
    order = np.argsort(rank)  # slots by leaf (rank 1 first)
    upper = np.cumsum(p[order])
    lower = upper - p[order]
    laws = np.zeros((segments, len(stored)))
    for k in range(segments):
        start, end = k / segments, (k + 1) / segments
        overlap = np.clip(np.minimum(upper, end) - np.maximum(lower, start), 0, None)
        laws[k, order] = overlap * segments
    return laws, p


def test_the_kept_item_follows_the_two_stage_law():
    """Two candidates (one per half of the stored rank law), one kept with probability w_j / sum w,
    w_j = r_hat_j^-alpha / p_j, r_hat_j = 1 + #{i : stored_i > fresh_j}. The law, enumerated over
    the candidate pairs, against 6,000 seeded draws: Pearson's chi-square, 3 degrees of freedom."""
    alpha, stored, fresh = 0.7, [0.9, 0.5, 0.2, 0.05], [0.1, 0.6, 0.95, 0.3]
    laws, p = segment_laws(stored, alpha, segments=2)
    r_hat = 1 + np.array([(np.array(stored) > f).sum() for f in fresh])
    w = r_hat**-alpha / p
    expected = np.zeros(4)
    for a, b in itertools.product(range(4), repeat=2):
        chance = laws[0, a] * laws[1, b]
        expected[a] += chance * w[a] / (w[a] + w[b])
        expected[b] += chance * w[b] / (w[a] + w[b])
    rb, _ = memory(stored, fresh, factor=2, batch_size=1, alpha=alpha)
    draws = 6000
    observed = np.bincount(torch.cat([rb.sample()["index"] for _ in range(draws)]).numpy(), minlength=4)
    chi2 = float(((observed - draws * expected) ** 2 / (draws * expected)).sum())
    assert chi2 < 16.27  # the 0.999 quantile of chi-square with 3 degrees of freedom
    assert abs(expected.sum() - 1) < 1e-12


def test_the_weights_at_beta_one_are_unbiased_for_the_memory_sum():
    """E[u_J x_J] = p_min sum_i x_i, p_min = N^-alpha / Z_N (the rank law's smallest probability),
    for any factor: the identity E[#_L(i)] = M p_i of the stratified first stage."""
    n, alpha = 40, 0.6
    gen = np.random.default_rng(3)
    stored, fresh = gen.random(n) ** 2, gen.random(n) ** 2
    rb, _ = memory(stored, fresh, factor=4, batch_size=8, alpha=alpha, beta=1.0)
    x = rb.storage.get(torch.arange(n))["x"].numpy()
    p_min = n**-alpha / (np.arange(1, n + 1.0) ** -alpha).sum()
    estimates = []
    for _ in range(3000):
        batch = rb.sample()
        estimates.append(float((batch["priority_weight"] * batch["x"]).mean()))
    estimates = np.array(estimates)
    error = estimates.mean() - p_min * x.sum()
    assert abs(error) < 4 * estimates.std() / len(estimates) ** 0.5


def test_the_batch_carries_the_weights_of_its_definition():
    """priority_weight = (q_hat_j / p_min)^-beta with q_hat_j = pi_j / mean_L(pi / p), and
    stored_probability = p_j, both from the candidates the sampler asked about."""
    n, alpha, beta = 30, 0.7, 0.5
    gen = np.random.default_rng(4)
    stored, fresh = gen.random(n), gen.random(n)
    rb, asked = memory(stored, fresh, factor=3, batch_size=5, alpha=alpha, beta=beta)
    p, _ = rank_law(stored, alpha)
    batch = rb.sample()
    candidates = asked[-1].numpy()
    assert candidates.size == 15
    assert set(batch["index"].tolist()) <= set(candidates.tolist())
    pi = (1 + np.array([(stored > f).sum() for f in fresh])) ** -alpha
    q_hat = pi / np.mean(pi[candidates] / p[candidates])
    kept = batch["index"].numpy()
    np.testing.assert_allclose(batch["stored_probability"].numpy(), p[kept], rtol=1e-12)
    np.testing.assert_allclose(batch["priority_weight"].numpy(), (q_hat[kept] / p.min()) ** -beta, rtol=1e-12)


def test_write_candidates_writes_every_candidates_fresh_error():
    stored, fresh = np.linspace(1.0, 0.1, 20), np.linspace(0.05, 0.5, 20)
    rb, asked = memory(stored, fresh, factor=4, batch_size=2, write=True)
    rb.sample()
    candidates = np.unique(asked[-1].numpy())
    keys = rb.sampler.stored_keys()
    np.testing.assert_array_equal(keys[candidates], fresh[candidates])
    untouched = np.setdiff1d(np.arange(20), candidates)
    np.testing.assert_array_equal(keys[untouched], stored[untouched])
    rb_off, _ = memory(stored, fresh, factor=4, batch_size=2, write=False)
    rb_off.sample()
    np.testing.assert_array_equal(rb_off.sampler.stored_keys(), stored)


def test_refusals_change_nothing_and_the_next_draw_works():
    with pytest.raises(ValueError, match="factor"):
        RankLaBERSampler(10, 0.7, 0.5, factor=0)
    with pytest.raises(ValueError, match="write_candidates"):
        RankLaBERSampler(10, 0.7, 0.5, write_candidates="yes")
    stored, fresh = np.linspace(1.0, 0.1, 10), np.linspace(0.1, 1.0, 10)
    rb, _ = memory(stored, fresh, factor=2, batch_size=3, write=True)
    reference, _ = memory(stored, fresh, factor=2, batch_size=3, write=True)
    good = rb.sampler.priority_fn
    for bad, error, match in (
        (None, RuntimeError, "LaBERSchedule"),
        (lambda index: torch.full((index.numel(),), float("nan")), ValueError, "non-finite"),
        (lambda index: torch.full((index.numel(),), -1.0), ValueError, "negative"),
        (lambda index: torch.zeros(1), ValueError, r"\(1,\) values for 6 slots"),
    ):
        rb.sampler.priority_fn = bad
        with pytest.raises(error, match=match):
            rb.sample()
        np.testing.assert_array_equal(rb.sampler.stored_keys(), stored)
    rb.sampler.priority_fn = good
    batch, expected = rb.sample(), reference.sample()
    torch.testing.assert_close(batch["index"], expected["index"])  # the generator was put back
    torch.testing.assert_close(batch["priority_weight"], expected["priority_weight"])


def test_a_restored_buffer_draws_the_same_batches():
    stored, fresh = np.linspace(1.0, 0.1, 50), np.random.default_rng(5).random(50)
    rb, _ = memory(stored, fresh, factor=4, batch_size=4, write=True)
    rb.sample()
    state = rb.state_dict()
    expected = [rb.sample() for _ in range(3)]
    restored, _ = memory(np.zeros(50), fresh, factor=4, batch_size=4, write=True, seed=9)
    restored.load_state_dict(state)
    for want in expected:
        got = restored.sample()
        torch.testing.assert_close(got["index"], want["index"])
        torch.testing.assert_close(got["priority_weight"], want["priority_weight"])


def test_laber_schedule_binds_the_fresh_td_error():
    """LaBERSchedule takes any FreshPrioritySampler: the rank sampler's priority_fn becomes the
    loss's td_error over the candidates."""
    rb, _ = memory(np.linspace(1, 0.1, 12), np.zeros(12), factor=2, batch_size=2)
    rb.sampler.priority_fn = None
    LaBERSchedule(rb, lambda data: data["x"].abs())
    slots = torch.tensor([3, 7])
    torch.testing.assert_close(rb.sampler.priority_fn(slots), rb.storage.get(slots)["x"].abs())
