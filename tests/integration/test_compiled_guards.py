"""``compile.guards=tensors`` on the fused step of the default run's scheme (DQN, Imp-PER on the
tensor tree, compiled): the step dynamo's full guards run, and a change to what the step read
from Python refused before anything changes (:mod:`torchrl_impper.trainers.traced_values`)."""

from __future__ import annotations

import pytest
import torch

from tests.integration.helpers import compose_config
from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.run import Run
from torchrl_impper.trainers.traced_values import TracedValueChanged

pytestmark = pytest.mark.slow  # two compiles (CONTRIBUTING.md, tiers)

STEPS = 4


def _run(root, guards: str) -> Run:
    cfg = compose_config("debug=smoke", "replay=impper", "compile.compile=true", f"compile.guards={guards}")
    run = Run(cfg, root / guards)
    for data in run.collector:  # the same seeded random-action frames in both
        run.replay.extend(data)
        if len(run.replay) >= cfg.collector.init_random_frames:
            break
    for _ in range(STEPS):
        run.train_step()
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("guards")
    return _run(root, "all"), _run(root, "tensors")


def _state(run: Run) -> list[torch.Tensor]:
    """The parameters, Adam's moments, the tree and the RNG: what a step changes."""
    opt = [t for s in run.agent.optimizer.state.values() for t in s.values()]
    return [
        *(p.detach().clone() for p in run.agent.loss.parameters()),
        *(t.clone() for t in opt),
        run.replay.sampler.tree.sums.clone(),
        torch.get_rng_state(),
    ]


def test_the_same_step_as_under_full_guards(runs) -> None:
    full, filtered = runs
    assert isinstance(filtered.update, FusedReplayStep) and filtered.update.traced.fixed
    assert filtered.update.step.guards == "tensors" and full.update.step.guards == "all"
    for a, b in zip(_state(full)[:-1], _state(filtered)[:-1], strict=True):  # the same graph's kernels
        assert torch.equal(a, b)


def test_a_changed_learning_rate_is_refused_with_nothing_changed(runs) -> None:
    _, run = runs
    group = run.agent.optimizer.param_groups[0]
    lr, before, updates = group["lr"], _state(run), run.counters.updates
    group["lr"] = lr * 10
    with pytest.raises(TracedValueChanged, match=r"\['lr'\] was 0.001 at .* first call and is 0.01"):
        run.train_step()
    assert run.counters.updates == updates
    for a, b in zip(before, _state(run), strict=True):  # the schedule, the draw and Adam did not run
        assert torch.equal(a, b)
    group["lr"] = lr  # put back: the next step runs
    run.train_step()
    assert run.counters.updates == updates + 1


def test_a_changed_priority_exponent_is_refused(runs) -> None:
    _, run = runs
    sampler = run.replay.sampler
    alpha = sampler._alpha
    sampler._alpha = 0.9
    with pytest.raises(TracedValueChanged, match=r"sampler\['_alpha'\] was 0.6"):
        run.train_step()
    sampler._alpha = alpha
    run.train_step()
