"""Exactness of the weights, unbiasedness of eq. 11, and what truncation trades (Fig. 7)."""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

from tests.pipelines import dqn_loss, transitions
from torchrl_impper import ImpPERLoss, impper_state, impper_weights, make_replay_buffer

ALPHA, BETA = 0.6, 0.4


def test_fresh_priorities_and_exact_sum_give_w_one_and_torchrl_per_weight():
    """Stored == fresh and Z exact: w = 1 and v = TorchRL's (p_j / p_min) ** -beta."""
    data = transitions(200)
    loss = ImpPERLoss(dqn_loss())
    fresh = loss.td_error(data.clone())

    impper = make_replay_buffer("impper", 200, batch_size=32, generator=torch.Generator().manual_seed(3))
    impper.extend(data.clone())
    impper.update_priority(torch.arange(200), fresh)
    impper.sampler.refit(fresh)  # predicted sum and min_q are now exact

    per = TensorDictReplayBuffer(
        storage=LazyTensorStorage(200),
        sampler=PrioritizedSampler(200, ALPHA, BETA),
        batch_size=32,
        generator=torch.Generator().manual_seed(3),
    )
    per.extend(data.clone())
    per.update_priority(torch.arange(200), fresh)

    batch, reference = impper.sample(), per.sample()
    torch.testing.assert_close(batch["index"], reference["index"])
    abs_td = loss.td_error(batch.clone())
    state = impper_state(batch)
    out = impper_weights(
        abs_td,
        batch["stored_probability"],
        state["predicted_sum"],
        state["min_q"],
        alpha=state["alpha"],
        eps=state["eps"],
        beta=state["beta"],
    )
    torch.testing.assert_close(out.importance, torch.ones(32, dtype=torch.float64), rtol=1e-5, atol=0)
    torch.testing.assert_close(out.per, reference["priority_weight"].double(), rtol=1e-5, atol=0)


def _synthetic_memory(n: int = 50, seed: int = 0):
    """Known fresh and (stale) stored |td| for n items, and a per-item function f."""
    rng = np.random.default_rng(seed)
    fresh = rng.gamma(2.0, 1.0, n)
    stored = rng.permutation(fresh)  # fully stale: every stored priority belongs to another time
    f = rng.normal(0.0, 1.0, n) + 2.0 * fresh  # correlated with the fresh priority
    q = fresh**ALPHA / (fresh**ALPHA).sum()
    return torch.as_tensor(fresh), torch.as_tensor(stored), torch.as_tensor(f), float((q * f).sum())


def _batch_estimates(tau_max: float | None, batches: int = 600, batch: int = 32):
    fresh, stored, f, truth = _synthetic_memory()
    n = fresh.numel()
    rb = make_replay_buffer(
        "impper", n, batch_size=batch, eps=1e-12, generator=torch.Generator().manual_seed(1)
    )
    rb.extend(TensorDict(f=f, batch_size=[n]))
    rb.update_priority(torch.arange(n), stored)
    z = float(((fresh + 1e-12) ** ALPHA).sum())
    stored_est, corrected = [], []
    for _ in range(batches):
        sample = rb.sample()
        j = sample["index"]
        w = impper_weights(
            fresh[j],
            sample["stored_probability"].double(),
            z,
            1.0,
            alpha=ALPHA,
            eps=1e-12,
            beta=0.0,
            tau_max=tau_max,
        ).importance
        stored_est.append(float(f[j].mean()))
        corrected.append(float((w * f[j]).mean()))
    return np.array(stored_est), np.array(corrected), truth


def test_importance_weights_are_unbiased_and_stored_sampling_is_not():
    stored_est, corrected, truth = _batch_estimates(tau_max=math.inf)
    stderr = corrected.std() / math.sqrt(len(corrected))
    assert abs(corrected.mean() - truth) < 4 * stderr
    stored_stderr = stored_est.std() / math.sqrt(len(stored_est))
    assert abs(stored_est.mean() - truth) > 10 * stored_stderr


def test_truncation_trades_variance_for_bounded_bias():
    fresh, stored, f, truth = _synthetic_memory()
    p, q = stored**ALPHA / (stored**ALPHA).sum(), fresh**ALPHA / (fresh**ALPHA).sum()
    truncated_mean = float((p * (q / p).clamp(0, math.sqrt(32)) * f).sum())  # exact E_p[w f]
    _, untruncated, _ = _batch_estimates(tau_max=math.inf)
    stored_est, truncated, _ = _batch_estimates(tau_max=None)  # sqrt(32)
    assert truncated.std() < untruncated.std()
    assert abs(truncated.mean() - truncated_mean) < 4 * truncated.std() / math.sqrt(len(truncated))
    bias = abs(truncated_mean - truth)
    assert 0 < bias < abs(float((p * f).sum()) - truth)  # biased, but less than stored sampling
