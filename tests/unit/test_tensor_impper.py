"""TensorImpPERSampler: ImpPERSampler's law, stamps and estimator on the tensor sum tree."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.unit.test_refusals_leave_state import assert_same
from torchrl_impper import ImpPERSampler, TensorImpPERSampler, TimestampWriter

N, ALPHA, EPS = 64, 0.6, 1e-6


def memory(sampler, seed: int = 0, batch: int = 16) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(N),
        sampler=sampler,
        writer=TimestampWriter(),
        batch_size=batch,
        generator=torch.Generator().manual_seed(seed),
    )


def test_it_draws_the_stored_law_and_hands_over_p_j():
    """Chi-square against P(j) = (|d_j| + eps)^alpha / sum_i (|d_i| + eps)^alpha on known
    priorities, and every drawn item's stored_probability is its P(j)."""
    n, draws = 8, 40
    rb = memory(TensorImpPERSampler(N, ALPHA, 0.4, EPS), batch=1000)
    rb.extend(TensorDict(obs=torch.arange(float(n)), batch_size=[n]))
    raw = torch.tensor([0.1, 2.0, 0.5, 4.0, 0.0, 1.0, 3.0, 0.25])
    rb.update_priority(torch.arange(n), raw)
    law = (raw.double() + EPS) ** ALPHA
    law /= law.sum()
    counts = np.zeros(n)
    for _ in range(draws):
        batch = rb.sample()
        index = batch["index"]
        np.testing.assert_allclose(batch["stored_probability"].numpy(), law[index].numpy(), rtol=1e-6)
        assert batch["stored_probability"].dtype == torch.get_default_dtype()
        counts += np.bincount(index.numpy(), minlength=n)
    assert stats.chisquare(counts, law.numpy() * counts.sum()).pvalue > 1e-3


def run(sampler, steps: int = 6) -> TensorDictReplayBuffer:
    """Writes, priority updates, a wrap of the memory, a refit and a prediction, as a run makes them."""
    rb = memory(sampler)
    g = torch.Generator().manual_seed(5)
    rb.extend(TensorDict(obs=torch.randn(48, 3, generator=g), batch_size=[48]))
    for _ in range(steps):  # replays of fixed slots (the two trees draw from different RNGs)
        rb.update_priority(torch.randint(len(rb), (16,), generator=g), torch.rand(16, generator=g) * 3)
        rb.extend(TensorDict(obs=torch.randn(7, 3, generator=g), batch_size=[7]))  # wraps at 64
    sampler.refit(torch.rand(len(rb), generator=g) * 2)
    sampler.predict()
    return rb


def test_its_stamps_and_estimator_are_imppersamplers():
    """The same writes and sweep as ImpPERSampler (on TorchRL's float32 trees): the same stamps,
    the same stored values and fit up to float32 rounding."""
    cpp, tensor = ImpPERSampler(N, ALPHA, 0.4, EPS), TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    torch.manual_seed(0)
    run(cpp)
    torch.manual_seed(0)
    run(tensor)
    assert_same(cpp.timestamps.state_dict(), tensor.timestamps.state_dict())
    np.testing.assert_allclose(tensor.stored_priorities(), cpp.stored_priorities(), rtol=1e-6)
    np.testing.assert_allclose(tensor.stored_minima(), cpp.stored_minima(), rtol=1e-6)
    assert tensor.stored_sum == pytest.approx(cpp.stored_sum, rel=1e-5)
    for key in ("predicted_sum", "min_q", "stored_sum", "feature_sum"):
        assert tensor.diagnostics()[key] == pytest.approx(cpp.diagnostics()[key], rel=1e-4), key


def test_its_state_round_trips_and_it_loads_imppersamplers_dump(tmp_path):
    sampler = TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    run(sampler)
    loaded = TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    memory(loaded, seed=9)  # a buffer's generator, which the state's RNG state overwrites
    loaded.load_state_dict(sampler.state_dict())
    assert_same(sampler.state_dict(), loaded.state_dict())
    sampler.dumps(tmp_path / "tensor")
    from_files = TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    memory(from_files, seed=9)
    from_files.loads(tmp_path / "tensor")
    assert_same(sampler.state_dict(), from_files.state_dict())
    cpp = ImpPERSampler(N, ALPHA, 0.4, EPS)  # a run checkpointed on the C++ trees
    run(cpp)
    cpp.dumps(tmp_path / "cpp")
    moved = TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    moved.loads(tmp_path / "cpp")
    np.testing.assert_array_equal(moved.stored_priorities(), cpp.stored_priorities())
    assert_same(cpp.timestamps.state_dict(), moved.timestamps.state_dict())
    assert moved.diagnostics() == cpp.diagnostics() | {"stored_sum": moved.stored_sum}
    assert moved.max_priority == pytest.approx(cpp.max_priority)
    with pytest.raises(ValueError, match="capacity"):
        TensorImpPERSampler(N + 1, ALPHA, 0.4, EPS).loads(tmp_path / "cpp")


def test_changing_alpha_retransforms_the_tree_as_imppersampler_does():
    cpp, tensor = ImpPERSampler(N, ALPHA, 0.4, EPS), TensorImpPERSampler(N, ALPHA, 0.4, EPS)
    for sampler in (cpp, tensor):
        torch.manual_seed(0)
        run(sampler)
        sampler.alpha = 0.9
    np.testing.assert_allclose(tensor.stored_priorities(), cpp.stored_priorities(), rtol=1e-5)
    assert tensor.model_coefficients is None  # the fit is in the old units: dropped
