"""The loss wrapper, the sampler's batches and the sweeps with the network on an accelerator.

Runs on ``IMPPER_TEST_DEVICE`` (default ``cuda``) and is skipped where that device is absent, so
the default CPU test run skips it; ``scripts/benchmarks/gpu_check.sh`` runs it on a GPU, and its CPU dry run
(``--device cpu``, ``tests/integration/test_gpu_check.py``) runs it on the CPU. Every test
compares the device's results with the same computation on the CPU: close, not equal (CUDA
kernels round differently).
"""

from __future__ import annotations

import os

import pytest
import torch

from tests.pipelines import dqn_loss, impper_batch, transitions
from torchrl_impper import ImpPERLoss, make_replay_buffer, make_schedule, sweep_td_error
from torchrl_impper.train import run

DEVICE = torch.device(os.environ.get("IMPPER_TEST_DEVICE", "cuda"))


def _available(device: torch.device) -> bool:
    if device.type == "cuda":
        return torch.cuda.is_available()
    return device.type == "cpu"


pytestmark = [
    pytest.mark.device,
    pytest.mark.skipif(not _available(DEVICE), reason=f"IMPPER_TEST_DEVICE={DEVICE} is not available"),
]


def grads(module):
    return [p.grad.detach().cpu() for p in module.parameters() if p.grad is not None]


@pytest.mark.parametrize("correction", ["impper", "per"])
def test_the_wrapper_trains_on_the_device_as_on_the_cpu(correction):
    data = transitions(300)
    on_cpu = ImpPERLoss(dqn_loss(0), correction=correction)
    rb, batch = impper_batch(data, on_cpu.td_error) if correction == "impper" else (None, _per_batch(data))
    on_device = ImpPERLoss(dqn_loss(0), correction=correction).to(DEVICE)
    cpu_batch, device_batch = batch.clone(), batch.clone().to(DEVICE)
    on_cpu(cpu_batch)["loss"].backward()
    out = on_device(device_batch)
    out["loss"].backward()
    assert out["loss"].device.type == DEVICE.type
    for got, want in zip(grads(on_device), grads(on_cpu), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(device_batch["td_error"].cpu(), cpu_batch["td_error"], rtol=1e-4, atol=1e-6)
    if rb is not None:  # the priority update takes the device's |d| and stamps the slots
        rb.update_tensordict_priority(device_batch)
        stored = torch.as_tensor(rb.sampler.stored_priorities(batch["index"])).float()
        expected = (device_batch["td_error"].cpu().reshape(-1).double() + rb.sampler.eps) ** rb.sampler.alpha
        torch.testing.assert_close(stored, expected.float(), rtol=1e-5, atol=1e-7)


def _per_batch(data):
    rb = make_replay_buffer("per", len(data), batch_size=32, generator=torch.Generator().manual_seed(0))
    rb.extend(data)
    rb.update_priority(
        torch.arange(len(data)), torch.rand(len(data), generator=torch.Generator().manual_seed(1))
    )
    return rb.sample()


@pytest.mark.parametrize("fraction", [1.0, 0.3])
def test_a_sweep_on_the_device_refits_as_on_the_cpu(fraction):
    data = transitions(400)

    def swept(device):
        loss = ImpPERLoss(dqn_loss(0)).to(device)
        rb = make_replay_buffer("impper", 500, batch_size=16, generator=torch.Generator().manual_seed(0))
        rb.extend(data.clone())
        schedule = make_schedule(
            "impper",
            rb,
            loss.td_error,
            refit_every=10,
            predict_every=5,
            device=device,
            sweep_fraction=fraction,
        )
        return schedule.step(), rb

    on_device, rb = swept(DEVICE)
    on_cpu, _ = swept(torch.device("cpu"))
    assert on_device.keys() == on_cpu.keys()
    for key, value in on_cpu.items():
        assert on_device[key] == pytest.approx(value, rel=1e-4, nan_ok=True), key
    fresh = sweep_td_error(rb, ImpPERLoss(dqn_loss(0)).to(DEVICE).td_error, device=DEVICE)
    assert fresh.device.type == "cpu" and fresh.shape == (400,)


def test_a_smoke_run_trains_on_the_device(tmp_path):
    from tests.integration.helpers import compose_config

    cfg = compose_config(
        "debug=smoke", f"device={DEVICE}", "replay=impper", "replay.schedule.sweep_fraction=0.5"
    )
    result = run(cfg, tmp_path)
    assert result["frames"] == 400 and result["eval_return"] == result["eval_return"]  # not NaN
