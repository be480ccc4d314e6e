"""LaBER-mean: the draw, its weights against the paper's formula, unbiasedness, refusals."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.pipelines import dqn_loss, transitions
from torchrl_impper import ImpPERLoss, LaBERSampler, LaBERSchedule, make_replay_buffer, make_schedule

EPS = 1e-6


def memory(n=100, factor=4, batch_size=8, seed=0):
    """A buffer whose items carry a known |d| (``abs_td``), and a priority_fn that reads it and
    records every large batch it is asked for."""
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(n),
        sampler=LaBERSampler(factor, EPS),
        batch_size=batch_size,
        generator=torch.Generator().manual_seed(seed),
    )
    abs_td = torch.rand(n, generator=torch.Generator().manual_seed(seed + 1), dtype=torch.float64) ** 3
    rb.extend(TensorDict(abs_td=abs_td, x=torch.randn(n, dtype=torch.float64), batch_size=[n]))
    asked = []

    def priority_fn(index):
        asked.append(index.clone())
        return rb.storage.get(index)["abs_td"]

    rb.sampler.priority_fn = priority_fn
    return rb, abs_td, asked


def test_weights_are_the_large_batch_mean_priority_over_the_item_priority():
    """The paper's LaBER-mean rule (cpprb's LaBERmean): u_j = mean_{i in L}(|d_i| + eps) / (|d_j| + eps)."""
    rb, abs_td, asked = memory()
    for _ in range(5):
        batch = rb.sample()
        (large,) = asked[-1:]
        assert large.numel() == 4 * 8
        assert set(batch["index"].tolist()) <= set(large.tolist())
        p_large = abs_td[large] + EPS
        expected = p_large.mean() / (abs_td[batch["index"]] + EPS)
        torch.testing.assert_close(batch["priority_weight"], expected.float(), rtol=1e-6, atol=0)


def test_the_draw_is_proportional_to_the_fresh_priorities():
    """Given the large batch L, slot i is kept with probability sum_{k in L, k = i} p_k / sum_L p.
    Summed over 5000 seeded draws, the observed counts match those probabilities (Pearson's
    chi-square, 5 degrees of freedom)."""
    rb, abs_td, asked = memory(n=6, factor=8, batch_size=1)
    p = abs_td + EPS
    observed, expected = torch.zeros(6, dtype=torch.float64), torch.zeros(6, dtype=torch.float64)
    for _ in range(5000):
        kept = rb.sample()["index"]
        large = asked[-1]
        observed[kept] += 1
        expected += torch.bincount(large, weights=p[large], minlength=6) / p[large].sum()
    chi2 = float(((observed - expected) ** 2 / expected).sum())
    assert chi2 < 20.5  # the 0.999 quantile of chi-square with 5 degrees of freedom


def test_the_weighted_batch_mean_is_an_unbiased_estimate_of_the_large_batch_mean():
    """E[(1/B) sum_j u_j x_j | L] = (1/|L|) sum_{i in L} x_i: the gradient estimate LaBER rests on."""
    rb, _, asked = memory(n=200, batch_size=16)
    errors = []
    for _ in range(4000):
        batch = rb.sample()
        large = asked[-1]
        estimate = (batch["priority_weight"].double() * batch["x"]).mean()
        errors.append(float(estimate - rb.storage.get(large)["x"].mean()))
    errors = torch.tensor(errors)
    assert abs(errors.mean()) < 4 * errors.std() / len(errors) ** 0.5


def test_the_dqn_pipeline_weights_the_loss_with_laber_weights():
    """The schedule binds loss.td_error; the batch's priority_weight is the LaBER weight of the
    fresh |d| the learner computes on it, and the loss is mean(u * l)."""
    data = transitions(300)
    loss = ImpPERLoss(dqn_loss(0), correction="per")
    rb = make_replay_buffer("laber", 300, batch_size=32, eps=EPS, generator=torch.Generator().manual_seed(0))
    rb.extend(data)
    make_schedule("laber", rb, loss.td_error)
    seen = []
    priority_fn = rb.sampler.priority_fn
    rb.sampler.priority_fn = lambda index: seen.append(priority_fn(index)) or seen[-1]
    batch = rb.sample()
    assert batch.batch_size == torch.Size([32])
    fresh = loss.td_error(batch.clone()).double() + EPS
    torch.testing.assert_close(
        batch["priority_weight"].double(), (seen[-1].double() + EPS).mean() / fresh, rtol=1e-5, atol=0
    )
    out = loss(batch.clone())
    reference = dqn_loss(0)
    reference.reduction, reference.use_prioritized_weights = "none", False
    per_sample = reference(batch.clone())["loss"]
    torch.testing.assert_close(out["loss"], (batch["priority_weight"] * per_sample).mean())
    rb.update_tensordict_priority(batch)  # TorchRL's no-op for a sampler without a tree


def test_refusals_leave_nothing_half_done():
    with pytest.raises(ValueError, match="factor"):
        LaBERSampler(0)
    with pytest.raises(ValueError, match="eps"):
        LaBERSampler(4, float("nan"))
    rb, _, _ = memory()
    rb.sampler.priority_fn = None
    with pytest.raises(RuntimeError, match="LaBERSchedule"):
        rb.sample()
    rb.sampler.priority_fn = lambda index: torch.full((index.numel(),), float("nan"))
    with pytest.raises(ValueError, match="non-finite"):
        rb.sample()
    rb.sampler.priority_fn = lambda index: torch.full((index.numel(),), -1.0)
    with pytest.raises(ValueError, match="negative"):
        rb.sample()
    per = make_replay_buffer("per", 10, batch_size=2)
    with pytest.raises(TypeError, match="LaBERSampler"):
        LaBERSchedule(per, lambda batch: batch["x"])


def test_a_restored_buffer_draws_the_same_batches():
    """The sampler keeps nothing; the buffer's checkpointed generator makes both draws repeat."""
    data, loss = transitions(200), ImpPERLoss(dqn_loss(0), correction="per")

    def buffer():
        rb = make_replay_buffer(
            "laber", 200, batch_size=8, eps=EPS, generator=torch.Generator().manual_seed(0)
        )
        make_schedule("laber", rb, loss.td_error)
        return rb

    rb = buffer()
    rb.extend(data)
    rb.sample()
    state = rb.state_dict()
    expected = [rb.sample()["index"] for _ in range(3)]
    restored = buffer()
    restored.load_state_dict(state)
    for want in expected:
        assert torch.equal(restored.sample()["index"], want)
