"""Self-normalised Imp-PER: u = w v / mean(w v) does not depend on Z~ or min_q."""

from __future__ import annotations

import numpy as np
import torch
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

from tests.pipelines import dqn_loss, impper_batch, transitions
from torchrl_impper import ImpPERLoss, impper_state, make_replay_buffer


def grads(module):
    return [p.grad.clone() for p in module.parameters() if p.grad is not None]


def test_weights_do_not_depend_on_the_predicted_sum_or_min_q():
    """The same batch with Z~ and min_q scaled by 7.3 and 0.01: the loss and every gradient are
    bit-identical, and the weights are the formula computed here in float64."""
    wrapped = ImpPERLoss(dqn_loss(0), correction="impper_sn")
    _, batch = impper_batch(transitions(200), wrapped.td_error)
    moved = batch.clone()
    moved["impper_state"][:, 0] *= 7.3  # predicted_sum
    moved["impper_state"][:, 1] *= 0.01  # min_q

    outs, gradients = [], []
    for data in (batch, moved):
        loss = ImpPERLoss(dqn_loss(0), correction="impper_sn")
        out = loss(data.clone())
        out["loss"].backward()
        outs.append(out)
        gradients.append(grads(loss))
    assert torch.equal(outs[0]["loss"], outs[1]["loss"])
    for a, b in zip(*gradients, strict=True):
        assert torch.equal(a, b)

    abs_td = wrapped.td_error(batch.clone()).double().numpy()
    state = {k: float(v[0]) for k, v in impper_state(batch).items()}
    p = batch["stored_probability"].double().numpy()
    priority = (abs_td + state["eps"]) ** state["alpha"]
    r = priority / p
    w = np.clip(r / r.mean(), 0.0, np.sqrt(len(r)))
    v = (priority / priority.min()) ** -state["beta"]
    u = w * v / (w * v).mean()
    np.testing.assert_allclose(float(outs[0]["weight_mean"]), 1.0, rtol=1e-6)
    np.testing.assert_allclose(float(outs[0]["weight_max"]), u.max(), rtol=1e-5)
    np.testing.assert_allclose(float(outs[0]["w_max"]), w.max(), rtol=1e-6)
    reference = dqn_loss(0)
    reference.reduction = "none"
    per_sample = reference(batch.clone())["loss"].detach().double().numpy()
    np.testing.assert_allclose(float(outs[0]["loss"]), (u * per_sample).mean(), rtol=1e-5)


def test_fresh_stored_priorities_give_torchrls_per_weights_over_their_batch_mean():
    """Stored == fresh: r_j / mean(r) = 1, so w = 1 and u = v / mean(v), where v is TorchRL's
    PER weight (p_j / p_min)^-beta up to a constant factor."""
    data = transitions(200)
    loss = ImpPERLoss(dqn_loss(), correction="impper_sn")
    fresh = loss.td_error(data.clone())
    sn = make_replay_buffer("impper_sn", 200, batch_size=32, generator=torch.Generator().manual_seed(3))
    sn.extend(data.clone())
    sn.update_priority(torch.arange(200), fresh)
    per = TensorDictReplayBuffer(
        storage=LazyTensorStorage(200),
        sampler=PrioritizedSampler(200, 0.6, 0.4),
        batch_size=32,
        generator=torch.Generator().manual_seed(3),
    )
    per.extend(data.clone())
    per.update_priority(torch.arange(200), fresh)
    batch, reference = sn.sample(), per.sample()
    assert torch.equal(batch["index"], reference["index"])

    out = loss(batch.clone())
    torch.testing.assert_close(out["w_max"], torch.tensor(1.0, dtype=out["w_max"].dtype), rtol=1e-5, atol=0)
    expected = reference["priority_weight"].double() / reference["priority_weight"].double().mean()
    torch.testing.assert_close(out["weight_max"].double(), expected.max(), rtol=1e-4, atol=0)
    assert out["clip_fraction"] == 0


def test_self_normalised_reads_what_imp_per_reads_and_reports_its_diagnostics():
    loss = ImpPERLoss(dqn_loss(), correction="impper_sn")
    assert loss.in_keys[-2:] == ["stored_probability", "impper_state"]
    out = loss(impper_batch(transitions(200), loss.td_error)[1])
    assert sorted(out.keys()) == sorted(loss.out_keys)
    assert "clip_fraction" in loss.out_keys
