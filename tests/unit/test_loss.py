"""The loss wrapper: gradients, DQN and DDPG, target updaters, |td| write-back, beta annealing."""

from __future__ import annotations

import pytest
import torch
from torchrl.data.replay_buffers.scheduler import LinearScheduler
from torchrl.objectives import HardUpdate, SoftUpdate

from tests.pipelines import ddpg_loss_and_data, dqn_loss, impper_batch, transitions
from torchrl_impper import IMPPER_STATE_FIELDS, ImpPERLoss, impper_state, impper_weights, make_replay_buffer
from torchrl_impper.objectives.weights import weight_terms


def manual_weights(batch, abs_td):
    state = impper_state(batch)
    return impper_weights(
        abs_td,
        batch["stored_probability"],
        state["predicted_sum"],
        state["min_q"],
        alpha=state["alpha"],
        eps=state["eps"],
        beta=state["beta"],
    )


def grads(module):
    return [p.grad.clone() for p in module.parameters() if p.grad is not None]


def test_dqn_gradients_equal_the_weighted_mean_of_per_sample_losses():
    wrapped = ImpPERLoss(dqn_loss(0))
    reference = dqn_loss(0)  # same seed, same weights
    reference.reduction = "none"
    _, batch = impper_batch(transitions(200), wrapped.td_error)

    out = wrapped(batch.clone())
    out["loss"].backward()

    per_sample_batch = batch.clone()
    per_sample = reference(per_sample_batch)["loss"]
    abs_td = per_sample_batch["td_error"].sqrt().reshape(-1)
    weights = manual_weights(batch, abs_td)
    expected = (weights.importance * weights.per).float().detach() * per_sample
    expected.mean().backward()

    torch.testing.assert_close(out["loss"], expected.mean())
    for got, want in zip(grads(wrapped), grads(reference), strict=True):
        torch.testing.assert_close(got, want)
    assert out["w_max"] <= 32**0.5 + 1e-9


def test_the_batch_gets_abs_td_error_for_the_priority_update():
    wrapped = ImpPERLoss(dqn_loss(0))
    rb, batch = impper_batch(transitions(200), wrapped.td_error)
    squared = dqn_loss(0)(batch.clone())  # noqa: F841 - writes the squared error in its input
    reference = batch.clone()
    dqn_loss(0)(reference)
    wrapped(batch)
    torch.testing.assert_close(batch["td_error"], reference["td_error"].sqrt())
    rb.update_tensordict_priority(batch)
    stored = torch.as_tensor(rb.sampler.stored_priorities(batch["index"])).float()
    expected = (batch["td_error"].reshape(-1) + 1e-8) ** 0.6
    torch.testing.assert_close(stored, expected, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("weight_actor", [False, True])
def test_ddpg_weights_the_critic_and_optionally_the_actor(weight_actor):
    loss, data = ddpg_loss_and_data(150)
    wrapped = ImpPERLoss(loss, weight_actor=weight_actor)
    _, batch = impper_batch(data, wrapped.td_error)
    out = wrapped(batch.clone())
    assert {"loss_value", "loss_actor", "w_mean", "v_mean", "ess", "clip_fraction"} <= set(out.keys())

    plain, _ = ddpg_loss_and_data(150)
    plain.reduction = "none"
    per_sample_batch = batch.clone()
    per_sample = plain(per_sample_batch)
    weights = manual_weights(batch, per_sample_batch["td_error"].sqrt().reshape(-1))
    u = (weights.importance * weights.per).float()
    torch.testing.assert_close(out["loss_value"], (u * per_sample["loss_value"]).mean())
    actor_expected = (
        (u * per_sample["loss_actor"]).mean() if weight_actor else per_sample["loss_actor"].mean()
    )
    torch.testing.assert_close(out["loss_actor"], actor_expected)


def test_corrections_none_and_per():
    data = transitions(200)
    uniform = ImpPERLoss(dqn_loss(0), correction="none")
    rb = make_replay_buffer("per", 200, batch_size=16, generator=torch.Generator().manual_seed(0))
    rb.extend(data)
    rb.update_priority(torch.arange(200), torch.rand(200))
    batch = rb.sample()
    per = ImpPERLoss(dqn_loss(0), correction="per")(batch.clone())
    plain = dqn_loss(0)
    plain.reduction, plain.use_prioritized_weights = "none", False
    per_sample = plain(batch.clone())["loss"]
    torch.testing.assert_close(per["loss"], (batch["priority_weight"] * per_sample).mean())
    torch.testing.assert_close(uniform(batch.clone())["loss"], per_sample.mean())


def test_hard_and_soft_target_updaters_work_on_the_inner_loss():
    wrapped = ImpPERLoss(dqn_loss(0))
    hard = HardUpdate(wrapped.loss_module, value_network_update_interval=1)
    with torch.no_grad():
        for p in wrapped.loss_module.value_network_params.values(True, True):
            p.add_(1.0)
    hard.step()
    hard.step()  # TorchRL's HardUpdate copies when its counter reaches the interval
    online = wrapped.loss_module.value_network_params.flatten_keys()
    target = wrapped.loss_module.target_value_network_params.flatten_keys()
    for key in online.keys():
        torch.testing.assert_close(online[key], target[key])

    loss, _ = ddpg_loss_and_data(10)
    wrapped = ImpPERLoss(loss)
    soft = SoftUpdate(wrapped.loss_module, tau=0.5)
    before = wrapped.loss_module.target_value_network_params.clone()
    with torch.no_grad():
        for p in wrapped.loss_module.value_network_params.values(True, True):
            p.add_(2.0)
    soft.step()
    after = wrapped.loss_module.target_value_network_params
    for key in before.keys(True, True):
        torch.testing.assert_close(after[key], before[key] + 1.0)


def test_beta_annealed_by_torchrl_scheduler_reaches_the_batch():
    rb, _ = impper_batch(transitions(100), ImpPERLoss(dqn_loss(0)).td_error)
    scheduler = LinearScheduler(rb, param_name="beta", final_value=1.0, num_steps=4)
    for _ in range(2):
        scheduler.step()
    assert rb.sampler.beta == pytest.approx(0.7)
    assert torch.allclose(impper_state(rb.sample())["beta"], torch.tensor(0.7, dtype=torch.float64))
    for _ in range(5):
        scheduler.step()
    assert rb.sampler.beta == pytest.approx(1.0)


def test_batches_already_sampled_keep_their_constants():
    rb, batch = impper_batch(transitions(100), ImpPERLoss(dqn_loss(0)).td_error)
    before = impper_state(batch)["predicted_sum"].clone()
    rb.update_priority(torch.arange(100), torch.rand(100) * 10)
    rb.sampler.predict()
    assert torch.equal(impper_state(batch)["predicted_sum"], before)
    assert not torch.equal(impper_state(rb.sample())["predicted_sum"], before)


def test_the_wrapper_names_the_keys_it_reads_and_prints():
    loss = ImpPERLoss(dqn_loss())
    assert loss.in_keys[-2:] == ["stored_probability", "impper_state"]
    assert set(loss.loss_module.in_keys) <= set(loss.in_keys)
    assert "ImpPERLoss" in repr(loss)
    out = loss(impper_batch(transitions(200), loss.td_error)[1])
    assert sorted(out.keys()) == sorted(loss.out_keys)
    assert ImpPERLoss(dqn_loss(), correction="per").in_keys[-1] == "priority_weight"


def reference_correction(inner, batch, correction):
    """The wrapper's forward written out step by step, as the operations it has always run:
    TorchRL's per-sample loss, |d| = sqrt of the written square, u from the batch's constants
    (float64, then float32), loss = mean(u * l). ``inner`` must have ``reduction="none"``.
    Returns the loss and the weights' float64 parts (the diagnostics), which show a last-bit
    change that the float32 ``u`` would round away."""
    per_sample, parts = inner(batch)["loss"], {}
    abs_td = batch["td_error"].clamp_min(0).sqrt()
    batch.set("td_error", abs_td)
    flat = abs_td.reshape(-1)
    if correction == "none":
        u = torch.ones_like(flat)
    elif correction == "per":
        u = batch["priority_weight"].reshape(-1).to(flat.dtype)
    else:
        state = dict(zip(IMPPER_STATE_FIELDS, batch["impper_state"].unbind(-1), strict=True))
        q = (flat + state["eps"]) ** state["alpha"] / state["predicted_sum"]
        w = (q / batch["stored_probability"].reshape(-1)).clamp(0.0, flat.numel() ** 0.5)
        v = (q / state["min_q"]) ** (-state["beta"])
        u = (w * v).to(flat.dtype)
        parts.update(w_mean=w.mean(), w_max=w.max(), v_mean=v.mean(), v_max=v.max())
        parts["terms"] = (flat, state, q, w, v)
    parts.update(weight_mean=u.mean(), weight_max=u.max())
    return (u * per_sample).mean(), parts


def correction_batch(correction, data, loss, alpha, beta, batch_size):
    if correction == "impper":
        rb, _ = impper_batch(data, loss.td_error, batch_size=batch_size)
        rb.sampler.alpha, rb.sampler.beta = alpha, beta
        rb.sampler.refit(torch.rand(len(data), generator=torch.Generator().manual_seed(7)))
        rb.update_priority(torch.arange(40), torch.full((40,), 0.25))  # Z~ and min_q now predicted
        rb.sampler.predict()
        return rb.sample()
    rb = make_replay_buffer(
        "per", len(data), batch_size=batch_size, generator=torch.Generator().manual_seed(0)
    )
    rb.sampler.beta = beta
    rb.extend(data)
    rb.update_priority(
        torch.arange(len(data)), torch.rand(len(data), generator=torch.Generator().manual_seed(7))
    )
    return rb.sample()


@pytest.mark.parametrize(
    "correction, alpha, beta, diagnostics, batch_size",
    [
        ("impper", 0.6, 0.4, False, 32),
        ("impper", 0.6, 1.0, True, 32),  # beta = 1 at the end of annealing: an exponent of -1
        ("impper", 0.5, 0.7, False, 256),  # alpha = 1/2: an exponent with a sqrt shortcut
        ("impper", 1.0, 0.4, True, 256),
        ("per", 0.6, 0.4, False, 32),
        ("per", 0.6, 1.0, True, 256),
        ("none", 0.6, 0.4, False, 32),
    ],
)
def test_loss_gradient_and_written_priorities_are_bit_identical_to_the_reference(
    correction, alpha, beta, diagnostics, batch_size
):
    """Not close: equal. The wrapper's shortcuts (no clamp, no no_grad contexts, no clipped mask
    off the logging steps, the inner loss read through a plain attribute) change no bit."""
    data = transitions(300)
    wrapped = ImpPERLoss(dqn_loss(0), correction=correction)
    wrapped.report_diagnostics = diagnostics
    batch = correction_batch(correction, data, wrapped, alpha, beta, batch_size)
    reference = dqn_loss(0)  # same seed, same weights
    reference.reduction, reference.use_prioritized_weights = "none", False

    trained, expected_batch = batch.clone(), batch.clone()
    out = wrapped(trained)
    out["loss"].backward()
    expected, parts = reference_correction(reference, expected_batch, correction)
    expected.backward()

    assert torch.equal(out["loss"], expected)
    assert torch.equal(trained["td_error"], expected_batch["td_error"])  # what the priority update reads
    for got, want in zip(grads(wrapped), grads(reference), strict=True):
        assert torch.equal(got, want)
    assert ("clip_fraction" in out.keys()) == (diagnostics and correction == "impper")
    terms = parts.pop("terms", None)
    for key, value in parts.items() if diagnostics else ():
        assert torch.equal(out[key], value), key
    if terms is not None:  # float64, item by item: a last-bit change the float32 u would hide
        flat, state, q, w, v = terms
        got = weight_terms(
            flat,
            batch["stored_probability"],
            *(state[name] for name in IMPPER_STATE_FIELDS),
            0.0,
            batch_size**0.5,
        )
        for mine, theirs in zip((got[0], got[2], got[3]), (q, w, v), strict=True):
            assert torch.equal(mine, theirs)
