"""FusedReplayStep: the draw, the learner's step and the priority write as one graph compute what
``rb.sample()``, the FusedStep and ``rb.update_tensordict_priority`` compute."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ListStorage, OneHot, RandomSampler, TensorDictReplayBuffer
from torchrl.envs import RewardScaling
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from tests.integration.helpers import compose_config
from tests.unit.test_refusals_leave_state import assert_same
from torchrl_impper import (
    CheckedPrioritizedSampler,
    FusedReplayStep,
    FusedStep,
    GatherStorage,
    ImpPERLoss,
    TensorImpPERSampler,
    TensorPrioritizedSampler,
    TimestampWriter,
)
from torchrl_impper._torchrl_compat import storage_data
from torchrl_impper.replay.checks import check_priority
from torchrl_impper.trainers.build import build

N, B, ALPHA, EPS = 200, 16, 0.6, 1e-6


def transitions(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    actions = torch.randint(2, (n,), generator=g)
    return TensorDict(
        observation=torch.randn(n, 4, generator=g),
        action=torch.nn.functional.one_hot(actions, 2),
        next=TensorDict(
            observation=torch.randn(n, 4, generator=g),
            reward=torch.randn(n, 1, generator=g),
            done=torch.rand(n, 1, generator=g) < 0.1,
            terminated=torch.rand(n, 1, generator=g) < 0.1,
            batch_size=[n],
        ),
        batch_size=[n],
    )


def learner(compile: bool = False, correction: str = "per") -> FusedStep:
    torch.manual_seed(0)
    spec = OneHot(2)
    actor = QValueActor(
        MLP(in_features=4, out_features=2, num_cells=[16]), in_keys=["observation"], spec=spec
    )
    inner = DQNLoss(actor, action_space=spec, delay_value=True, double_dqn=True)
    loss = ImpPERLoss(inner, correction=correction)
    opt = torch.optim.Adam(inner.value_network_params.values(True, True), lr=1e-2)
    return FusedStep(loss, opt, ("loss",), grad_clip=10.0, compile=compile)


def buffer(storage=None, sampler=None, fill: bool = True, **options) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=storage if storage is not None else GatherStorage(N),
        sampler=sampler if sampler is not None else TensorPrioritizedSampler(N, ALPHA, 0.4, EPS),
        batch_size=B,
        generator=torch.Generator().manual_seed(1),
        **options,
    )
    if fill:
        rb.extend(transitions(N - 50))  # 50 slots never written: no draw may land there
    return rb


def impper_buffer() -> TensorDictReplayBuffer:
    return buffer(sampler=TensorImpPERSampler(N, ALPHA, 0.4, EPS), writer=TimestampWriter())


# scheme -> (the buffer, the loss's correction)
SCHEMES = {"per": (buffer, "per"), "impper": (impper_buffer, "impper")}


def three_calls(rb: TensorDictReplayBuffer, step: FusedStep) -> torch.Tensor:
    batch = rb.sample()
    step(batch)
    rb.update_tensordict_priority(batch)
    return batch["index"]


@pytest.mark.parametrize("scheme", SCHEMES)
def test_eager_equals_the_three_calls_bit_for_bit(scheme):
    """Same generator state, same data: every step draws the same slots, and the networks, Adam's
    state and the whole sampler (both trees; Imp-PER's stamps, measured priorities and estimator)
    end equal, exactly."""
    make, correction = SCHEMES[scheme]
    rb_a, rb_b = make(), make()
    step_a, step_b = learner(correction=correction), learner(correction=correction)
    fused = FusedReplayStep(rb_b, step_b)
    for _ in range(8):
        index = three_calls(rb_a, step_a)
        fused()
        assert torch.equal(fused.last_index, index)
        assert int(index.max()) < len(rb_a)  # never an unwritten slot
        rb_a.extend(transitions(3, seed=index.sum().item()))  # new items at the running max
        rb_b.extend(transitions(3, seed=index.sum().item()))
    for p, q in zip(step_a.loss.parameters(), step_b.loss.parameters(), strict=True):
        assert torch.equal(p, q)
    assert_same(rb_a.sampler.state_dict(), rb_b.sampler.state_dict())
    state_a, state_b = step_a.optimizer.state_dict()["state"], step_b.optimizer.state_dict()["state"]
    assert all(torch.equal(state_a[k]["exp_avg"], state_b[k]["exp_avg"]) for k in state_a)


def test_the_written_leaves_are_the_definition_and_the_max_is_raised():
    """After a step, each drawn slot's leaf is (|delta_j| + eps)^alpha of the |delta| the step
    returned (PER's stored priority), the root is the sum of the leaves, and new items get the
    running max of the raw |delta| (PER's rule)."""
    rb = buffer()
    fused = FusedReplayStep(rb, learner())
    rb.update_priority(torch.arange(N - 50), torch.full((N - 50,), 1e-3))  # below any |delta| here
    fused()
    raw = fused.last_priority.reshape(-1).double()
    leaves = rb.sampler.tree.leaves
    np.testing.assert_allclose(leaves[fused.last_index].numpy(), ((raw + EPS) ** ALPHA).numpy(), rtol=1e-12)
    assert float(rb.sampler.tree.sums[1]) == pytest.approx(float(leaves.sum()), rel=1e-12)
    assert rb.sampler.default_priority == pytest.approx(float(raw.max()))


@pytest.mark.slow
@pytest.mark.parametrize("scheme", SCHEMES)
def test_compiled_matches_eager(scheme):
    """Compiled (one graph), the step computes the eager one's update within float rounding."""
    make, correction = SCHEMES[scheme]
    rb_a, rb_b = make(), make()
    eager = FusedReplayStep(rb_a, learner(correction=correction))
    compiled = FusedReplayStep(rb_b, learner(compile=True, correction=correction))
    for _ in range(4):
        eager(), compiled()
        assert torch.equal(compiled.last_index, eager.last_index)
        torch.testing.assert_close(compiled.last_priority, eager.last_priority, rtol=1e-5, atol=1e-6)
    for p, q in zip(eager.step.loss.parameters(), compiled.step.loss.parameters(), strict=True):
        torch.testing.assert_close(q, p, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(rb_b.sampler.tree.sums, rb_a.sampler.tree.sums, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize(
    ("rb", "reason"),
    [
        (lambda: buffer(sampler=RandomSampler()), "the buffer has RandomSampler"),
        (lambda: buffer(sampler=CheckedPrioritizedSampler(N, ALPHA, 0.4)), "has CheckedPrioritizedSampler"),
        (lambda: buffer(storage=ListStorage(N)), "1-D tensor storage, the buffer has ListStorage"),
        (lambda: buffer(transform=RewardScaling(0.0, 2.0, in_keys=[("next", "reward")])), "has a transform"),
        (lambda: buffer(storage=LazyTensorStorage(N, ndim=2), fill=False), "1-D tensor storage"),
    ],
)
def test_what_it_cannot_draw_from_is_refused_by_name(rb, reason):
    with pytest.raises(TypeError, match=reason):
        FusedReplayStep(rb(), learner())


def test_a_step_that_already_ran_on_a_batch_is_drawn_for_by_its_entry():
    """A FusedStep used on sampled batches first, then wrapped: the wrapper reads the entry the
    step fixed, and goes on as the three calls go on."""
    rb_a, rb_b = buffer(), buffer()
    step_a, step_b = learner(), learner()
    three_calls(rb_a, step_a), three_calls(rb_b, step_b)
    assert step_a.entry_keys is not None
    fused = FusedReplayStep(rb_a, step_a)
    for _ in range(3):
        fused()
        assert torch.equal(fused.last_index, three_calls(rb_b, step_b))
    assert torch.equal(rb_a.sampler.tree.sums, rb_b.sampler.tree.sums)


def test_an_empty_memory_and_a_bad_batch_size_are_refused():
    rb = TensorDictReplayBuffer(
        storage=GatherStorage(N), sampler=TensorPrioritizedSampler(N, ALPHA, 0.4), batch_size=B
    )
    fused = FusedReplayStep(rb, learner())
    with pytest.raises(RuntimeError, match="empty"):
        fused()
    with pytest.raises(ValueError, match="batch_size"):
        FusedReplayStep(buffer(), learner(), batch_size=0)


def test_a_nan_priority_is_refused_with_the_tree_unchanged_and_the_next_step_works():
    rb = buffer()
    fused = FusedReplayStep(rb, learner())
    fused()
    sums, mins = rb.sampler.tree.sums.clone(), rb.sampler.tree.mins.clone()
    params = [p.detach().clone() for p in fused.step.loss.parameters()]
    adam = copy.deepcopy(fused.step.optimizer.state_dict())
    stored_reward = storage_data(rb.storage)["next", "reward"]  # the tensor the step gathers from
    reward = stored_reward.clone()
    stored_reward.fill_(torch.nan)
    with pytest.raises(ValueError) as refused:
        fused()
    with pytest.raises(ValueError) as reference:  # the error update_priority gives for the same values
        check_priority(torch.tensor([float("nan")]), 1)
    assert str(refused.value).split(":")[0] == str(reference.value).split(":")[0]
    assert torch.equal(rb.sampler.tree.sums, sums) and torch.equal(rb.sampler.tree.mins, mins)
    stored_reward.copy_(reward)
    with torch.no_grad():  # the refused batch's Adam step ran on NaN gradients: the learner put back
        for p, saved in zip(fused.step.loss.parameters(), params, strict=True):
            p.copy_(saved)
    fused.step.optimizer.load_state_dict(adam)
    fused()
    assert torch.isfinite(fused.last_priority).all() and torch.isfinite(rb.sampler.tree.sums).all()


def test_the_tensor_tree_loads_torchrls_dump(tmp_path):
    """A memory checkpointed on TorchRL's C++ trees continues on the tensor tree: the same
    leaves (so the same law), the same running max."""
    cpp = CheckedPrioritizedSampler(N, ALPHA, 0.4, EPS)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(N), sampler=cpp, batch_size=B)
    rb.extend(transitions(N - 50))
    raw = torch.rand(N - 50, generator=torch.Generator().manual_seed(3)) * 5
    rb.update_priority(torch.arange(N - 50), raw)
    cpp.dumps(tmp_path)
    tensor = TensorPrioritizedSampler(N, ALPHA, 0.4, EPS)
    tensor.loads(tmp_path)
    expected = ((raw.double() + EPS) ** ALPHA).float().double()  # TorchRL's trees hold float32
    np.testing.assert_allclose(tensor.tree.leaves[: N - 50].numpy(), expected.numpy(), rtol=1e-6)
    assert (tensor.tree.leaves[N - 50 :] == 0).all() and tensor.tree.minimum() == pytest.approx(
        float(expected.min())
    )
    assert tensor.default_priority == pytest.approx(float(raw.max()), rel=1e-6)
    with pytest.raises(ValueError, match="capacity"):
        TensorPrioritizedSampler(N + 1, ALPHA, 0.4, EPS).loads(tmp_path)


@pytest.mark.parametrize(
    ("overrides", "step", "sampler"),
    [
        (["replay=per", "compile.compile=true"], "FusedReplayStep", "TensorPrioritizedSampler"),
        (
            ["replay=per", "compile.compile=true", "replay.tree=torchrl"],
            "FusedStep",
            "CheckedPrioritizedSampler",
        ),
        (["replay=per"], "GradientStep", "CheckedPrioritizedSampler"),  # eager: the C++ trees
        (["replay=impper", "compile.compile=true"], "FusedReplayStep", "TensorImpPERSampler"),
        (["replay=impper", "compile.compile=true", "replay.tree=torchrl"], "FusedStep", "ImpPERSampler"),
        (["replay=laber", "compile.compile=true"], "FusedStep", "LaBERSampler"),
        (  # TD3's delayed actor step is in the graph (its Adam masked by the schedule)
            ["replay=impper", "compile.compile=true", "algo=td3", "env=inverted_pendulum"],
            "FusedReplayStep",
            "TensorImpPERSampler",
        ),
        (
            ["replay=per", "compile.compile=true", "replay.n_steps=3"],
            "FusedStep",
            "CheckedPrioritizedSampler",
        ),
    ],
)
def test_the_trainer_draws_inside_the_step_where_the_run_allows_it(overrides, step, sampler):
    parts = build(compose_config("debug=smoke", *overrides))
    try:
        assert (type(parts.update).__name__, type(parts.replay.sampler).__name__) == (step, sampler)
    finally:
        parts.close()


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        (["replay=per", "replay.tree=tensor"], "compile.compile=false"),
        (["replay=uniform", "replay.tree=tensor", "compile.compile=true"], "has no tensor-tree form"),
        (
            ["replay=impper", "replay.tree=tensor", "compile.compile=true", "replay.sampler.reduction=min"],
            "sets reduction='min', which torchrl_impper.TensorImpPERSampler does not take",
        ),
        (
            ["replay=per", "replay.tree=tensor", "compile.compile=true", "replay.n_steps=3"],
            "replay.n_steps=3",
        ),
    ],
)
def test_replay_tree_tensor_is_refused_where_it_does_not_apply(overrides, reason):
    with pytest.raises(ValueError, match=f"replay.tree=tensor: .*{reason}"):
        build(compose_config("debug=smoke", *overrides))
