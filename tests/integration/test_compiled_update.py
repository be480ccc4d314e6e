"""``compile.compile=true``: the compiled learner step computes the eager one's update."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.integration.helpers import compose_config
from torchrl_impper.trainers.run import Run

pytestmark = pytest.mark.slow  # every test here takes seconds (CONTRIBUTING.md, tiers)

STEPS = 6


def _trainer(tmp_path, compiled: bool, scheme: str) -> Run:
    # replay.tree=torchrl: both on TorchRL's C++ trees, so that both draw the same batches (the
    # tensor tree's draw inside the compiled step is compared with its eager self in
    # tests/unit/test_fused_replay.py)
    cfg = compose_config(
        "debug=smoke", f"replay={scheme}", f"compile.compile={str(compiled).lower()}", "replay.tree=torchrl"
    )
    trainer = Run(cfg, tmp_path / ("compiled" if compiled else "eager"))
    for data in trainer.collector:  # the same seeded random-action frames in both
        trainer.replay.extend(data)
        if len(trainer.replay) >= cfg.collector.init_random_frames:
            break
    return trainer


@pytest.mark.parametrize("scheme", ["impper"])
def test_compiled_step_matches_eager(tmp_path, scheme: str) -> None:
    eager, compiled = _trainer(tmp_path, False, scheme), _trainer(tmp_path, True, scheme)
    assert compiled.update.compiled and not eager.update.compiled
    for step in range(STEPS):
        for trainer in (eager, compiled):
            trainer.agent.loss.report_diagnostics = (
                step % 2 == 0
            )  # eager honours it; FusedStep computes them always
            trainer.train_step()
        a, b = eager.last_output, compiled.last_output
        torch.testing.assert_close(b["loss"], a["loss"], rtol=1e-5, atol=1e-6)
        if step % 2 == 0:
            torch.testing.assert_close(b["weight_mean"], a["weight_mean"], rtol=1e-5, atol=1e-6)
    for (name, p), q in zip(
        eager.agent.loss.named_parameters(), compiled.agent.loss.parameters(), strict=True
    ):
        torch.testing.assert_close(q, p, rtol=1e-5, atol=1e-6, msg=lambda m, name=name: f"{name}: {m}")
    # the priorities the loss wrote back went into the same slots with the same values
    np.testing.assert_allclose(
        compiled.replay.sampler.stored_priorities(), eager.replay.sampler.stored_priorities(), rtol=1e-5
    )
