"""The fused gradient step: Adam and the clip against their definitions, the step against the
eager loss -> backward -> clip -> torch.optim.Adam, its refusals, and its optimiser state."""

from __future__ import annotations

import copy
import functools
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_impper import FusedStep, ImpPERLoss
from torchrl_impper._torchrl_compat import compiled_graph_count
from torchrl_impper.envs import make_env
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import AGENTS
from torchrl_impper.trainers.fused_step import CompileClock, adam_update, clip_to_total_norm, fusable
from torchrl_impper.trainers.traced_values import TracedValueChanged
from torchrl_impper.trainers.update import GradientStep, learner_step

B, OBS, ACTIONS = 8, 3, 2


def textbook_adam(theta, grads, lr, beta1, beta2, eps):
    """Kingma and Ba's Algorithm 1 with PyTorch's placement of eps, in float64 Python numbers."""
    m = v = 0.0
    for t, g in enumerate(grads, start=1):
        m = beta1 * m + (1 - beta1) * g
        v = beta2 * v + (1 - beta2) * g * g
        theta -= lr / (1 - beta1**t) * m / (math.sqrt(v) / math.sqrt(1 - beta2**t) + eps)
    return theta


def test_adam_update_is_the_textbook_rule():
    grads = [0.3, -1.2, 0.05, 2.0]
    p, m, v, t = (
        [torch.tensor([1.5], dtype=torch.float64)],
        [torch.zeros(1, dtype=torch.float64)],
        [torch.zeros(1, dtype=torch.float64)],
        [torch.tensor(0.0)],
    )
    for g in grads:
        adam_update(
            p, [torch.tensor([g], dtype=torch.float64)], m, v, t, lr=0.01, beta1=0.9, beta2=0.99, eps=1e-3
        )
    assert float(t[0]) == len(grads)
    assert float(p[0]) == pytest.approx(textbook_adam(1.5, grads, 0.01, 0.9, 0.99, 1e-3), rel=1e-12)


def test_clip_scales_by_the_total_norm_only_above_the_bound():
    grads = [torch.tensor([3.0, 0.0]), torch.tensor([[4.0]])]
    clipped, norm = clip_to_total_norm(grads, 1.0)
    assert float(norm) == 5.0
    assert clipped[0].tolist() == pytest.approx([3 / (5 + 1e-6), 0.0]) and clipped[1].item() == pytest.approx(
        4 / (5 + 1e-6)
    )
    kept, _ = clip_to_total_norm(grads, 10.0)  # below the bound: unchanged
    assert kept[0].tolist() == [3.0, 0.0] and kept[1].item() == 4.0


def dqn(correction: str = "none", lr: float = 1e-2, **adam):
    torch.manual_seed(0)
    spec = OneHot(ACTIONS)
    actor = QValueActor(
        MLP(in_features=OBS, out_features=ACTIONS, num_cells=[16]), in_keys=["obs"], spec=spec
    )
    inner = DQNLoss(actor, action_space=spec, delay_value=True, double_dqn=True)
    inner.make_value_estimator(gamma=0.9)
    loss = ImpPERLoss(inner, correction=correction)
    optimizer = torch.optim.Adam(inner.value_network_params.values(True, True), lr=lr, eps=1e-4, **adam)
    return loss, optimizer


def batch(seed: int, with_weights: bool = False) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    done = torch.rand(B, 1, generator=g) < 0.2
    td = TensorDict(
        obs=torch.randn(B, OBS, generator=g),
        action=torch.eye(ACTIONS)[torch.randint(ACTIONS, (B,), generator=g)],
        index=torch.arange(B),  # not read by the loss: it stays out of the step's entry
        next=TensorDict(
            obs=torch.randn(B, OBS, generator=g),
            reward=torch.randn(B, 1, generator=g),
            done=done,
            terminated=done,
        ),
        batch_size=[B],
    )
    if with_weights:
        td["priority_weight"] = torch.rand(B, generator=g) + 0.5
    return td


def eager_reference(loss, optimizer, data, clip):
    out = loss(data)
    out["loss"].backward()
    torch.nn.utils.clip_grad_norm_(list(loss.parameters()), clip)
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)
    return out


@pytest.mark.parametrize("correction", ["none", "per"])
def test_the_step_is_the_eager_update(correction):
    """Five steps with a clip that binds: the parameters, Adam's state, the loss and the |td|
    written into the batch equal those of loss -> backward -> clip_grad_norm_ -> torch.optim.Adam."""
    loss, optimizer = dqn(correction)
    ref_loss, ref_opt = dqn(correction)
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=0.5, compile=False)
    for seed in range(5):
        data, ref_data = batch(seed, correction == "per"), batch(seed, correction == "per")
        out = step(data)
        ref = eager_reference(ref_loss, ref_opt, ref_data, 0.5)
        torch.testing.assert_close(out["loss"], ref["loss"].detach(), rtol=1e-6, atol=1e-7)
        torch.testing.assert_close(data["td_error"], ref_data["td_error"], rtol=1e-6, atol=1e-7)
    for p, q in zip(loss.parameters(), ref_loss.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-7)
    state, ref_state = optimizer.state_dict()["state"], ref_opt.state_dict()["state"]
    assert state.keys() == ref_state.keys()
    for key in state:
        assert float(state[key]["step"]) == float(ref_state[key]["step"]) == 5
        torch.testing.assert_close(
            state[key]["exp_avg_sq"], ref_state[key]["exp_avg_sq"], rtol=1e-5, atol=1e-9
        )


def test_torch_adam_resumes_from_the_steps_state():
    """The step keeps torch.optim.Adam's own state: an Adam loaded from its state_dict goes on."""
    loss, optimizer = dqn()
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=10.0, compile=False)
    for seed in range(3):
        step(batch(seed))
    fresh_loss, _ = dqn()
    fresh_loss.load_state_dict(loss.state_dict())  # (new parameter objects: a new Adam over them)
    fresh_opt = torch.optim.Adam(
        fresh_loss.loss_module.value_network_params.values(True, True), lr=1e-2, eps=1e-4
    )
    fresh_opt.load_state_dict(copy.deepcopy(optimizer.state_dict()))  # load_state_dict shares tensors
    step(batch(3))
    eager_reference(fresh_loss, fresh_opt, batch(3), 10.0)
    for p, q in zip(loss.parameters(), fresh_loss.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-7)
    assert float(fresh_opt.state_dict()["state"][0]["step"]) == 4


def test_compiled_step_matches_the_eager_one():
    loss, optimizer = dqn("per")
    ref_loss, ref_opt = dqn("per")
    compiled = FusedStep(loss, optimizer, ("loss",), grad_clip=0.5)
    eager = FusedStep(ref_loss, ref_opt, ("loss",), grad_clip=0.5, compile=False)
    graphs = compiled_graph_count()
    for seed in range(3):
        loss.report_diagnostics = ref_loss.report_diagnostics = seed == 1
        a, b = compiled(batch(seed, True)), eager(batch(seed, True))
        torch.testing.assert_close(a["loss"], b["loss"], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(a["ess"], b["ess"], rtol=1e-5, atol=1e-6)  # always computed
        assert loss.report_diagnostics == (seed == 1)  # the flag as the caller left it
    assert compiled_graph_count() == graphs + 1  # one graph, whatever the flag
    for p, q in zip(loss.parameters(), ref_loss.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("compile", [False, True])
def test_td_error_is_the_losss_fresh_td_error_and_changes_nothing(compile):
    """FusedStep.td_error (LaBER's per-step pass) is loss.td_error on the batch, before and after
    a step (the first call fixes the entry); it changes no parameter and no Adam state."""
    loss, optimizer = dqn("per")
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=0.5, compile=compile)
    for seed in (0, 1):
        before = [p.clone() for p in loss.parameters()]
        got = step.td_error(batch(seed, True))
        expected = loss.td_error(batch(seed, True))
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
        assert all(torch.equal(p, q) for p, q in zip(loss.parameters(), before, strict=True))
        step(batch(seed + 10, True))
    assert float(optimizer.state_dict()["state"][0]["step"]) == 2


@pytest.mark.parametrize(
    ("make", "error", "words"),
    [
        (lambda p: torch.optim.SGD(p, lr=0.1), TypeError, "got SGD"),
        (lambda p: torch.optim.Adam(p, weight_decay=0.1), ValueError, "weight_decay=0.1"),
        (lambda p: torch.optim.Adam(p, amsgrad=True), ValueError, "amsgrad=True"),
    ],
)
def test_an_optimiser_it_does_not_run_is_refused_untouched(make, error, words):
    loss, _ = dqn()
    optimizer = make(loss.loss_module.value_network_params.values(True, True))
    with pytest.raises(error, match=words):
        FusedStep(loss, optimizer, ("loss",), grad_clip=1.0, compile=False)
    assert not optimizer.state  # no state was made


def test_a_bad_clip_is_refused():
    loss, optimizer = dqn()
    with pytest.raises(ValueError, match="grad_clip=0"):
        FusedStep(loss, optimizer, ("loss",), grad_clip=0, compile=False)


def test_a_batch_without_a_key_the_loss_reads_changes_nothing():
    loss, optimizer = dqn()
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=1.0, compile=False)
    step(batch(0))
    before = [p.clone() for p in loss.parameters()]
    bad = batch(1).exclude("obs")
    with pytest.raises(KeyError, match="obs"):
        step(bad)
    assert all(torch.equal(p, q) for p, q in zip(loss.parameters(), before, strict=True))
    assert float(optimizer.state_dict()["state"][0]["step"]) == 1


def test_a_tensor_without_gradient_in_a_group_is_left_as_adam_leaves_it():
    """DDPG's actor group holds its action bounds, which need no gradient: Adam skips them."""
    loss, _ = dqn()
    bound = torch.ones(1)
    params = [*loss.loss_module.value_network_params.values(True, True), bound]
    optimizer = torch.optim.Adam(params, lr=1e-2)
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=1.0, compile=False)
    step(batch(0))
    assert bound.tolist() == [1.0] and bound not in optimizer.state
    assert float(optimizer.state[params[0]]["step"]) == 1


def test_the_compile_clock_counts_the_calls_that_compiled_only():
    clock = CompileClock()
    double = torch.compile(lambda x: x * 2.0)
    clock(double, torch.ones(3))
    compiled = clock.seconds
    assert compiled > 0
    clock(double, torch.ones(3))  # cached: not counted
    clock(torch.add, torch.ones(3), 1.0)  # eager: not counted
    assert clock.seconds == compiled


def test_a_lazy_network_gets_its_adam_state_at_the_first_step():
    """The README's pipeline builds its MLP lazily (no in_features): the step is made before the
    first forward, and its first call gives the parameters their shapes before Adam's state."""
    torch.manual_seed(0)
    spec = OneHot(ACTIONS)
    actor = QValueActor(MLP(out_features=ACTIONS, num_cells=[16]), in_keys=["obs"], spec=spec)
    inner = DQNLoss(actor, action_space=spec, delay_value=True)
    loss = ImpPERLoss(inner, correction="none")
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=10.0, compile=False)
    step(batch(0))
    assert all(float(optimizer.state[p]["step"]) == 1 for p in loss.parameters() if p.requires_grad)


def test_a_first_batch_the_loss_refuses_leaves_the_next_valid_one_working():
    loss, optimizer = dqn()
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=1.0, compile=False)
    before = [p.clone() for p in loss.parameters()]
    with pytest.raises(KeyError):
        step(batch(0).exclude("obs"))
    assert all(torch.equal(p, q) for p, q in zip(loss.parameters(), before, strict=True))
    step(batch(1))
    assert float(optimizer.state_dict()["state"][0]["step"]) == 1


def td3(policy_delay: int = 2, reference: bool = False):
    """The trainers' TD3 agent on InvertedPendulum (two critics, target policy smoothing, the
    actor's Adam on the delayed schedule) and a batch of the env's own random-action frames. As
    ``reference``, its two Adams are torch.optim.Adam's default loop (``algo.fused_adam=false``;
    the trainers' fused kernel rounds differently), as this module's DQN reference is."""
    overrides = ["algo=td3", "env=inverted_pendulum", "algo.hidden=[16,16]", "algo.adam_eps=1e-4"]
    cfg = compose_job([*overrides, f"algo.policy_delay={policy_delay}", f"algo.fused_adam={not reference}"])
    torch.manual_seed(0)
    env = make_env(cfg.env, seed=0)
    agent = AGENTS["td3"](cfg, env, functools.partial(ImpPERLoss, correction="none"))
    torch.manual_seed(1)
    frames = env.rollout(B * 6, break_when_any_done=False)
    return agent, frames


def td3_step(agent, compile: bool = False) -> FusedStep:
    return FusedStep(agent.loss, agent.optimizer, agent.loss_keys, grad_clip=agent.grad_clip, compile=compile)


def test_td3s_delayed_actor_update_is_the_eager_schedule():
    """Five steps at policy_delay 2 against the eager loss -> backward -> clip -> DelayedPolicyUpdates
    (the critics' torch.optim.Adam every step, the actor's at steps 2 and 4): the parameters and
    Adam's state agree; between its updates the actor does not move at all; the schedule's count
    and each Adam's step count are the eager path's."""
    agent, frames = td3()
    ref, _ = td3(reference=True)
    step, ref_step = td3_step(agent), GradientStep(ref)
    actor = list(agent.loss.loss_module.actor_network_params.values(True, True))
    for k in range(5):
        before = [p.clone() for p in actor]
        torch.manual_seed(100 + k)  # TD3's target policy smoothing draws noise in the loss
        step(frames[k * B : (k + 1) * B].clone())
        torch.manual_seed(100 + k)
        ref_step(frames[k * B : (k + 1) * B].clone())
        moved = any(not torch.equal(p, q) for p, q in zip(actor, before, strict=True))
        assert moved == ((k + 1) % 2 == 0), k  # the actor's Adam ran at steps 2 and 4 only
    for p, q in zip(agent.loss.parameters(), ref.loss.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
    assert agent.optimizer.steps == ref.optimizer.steps == 5
    for name, count in (("critic", 5), ("actor", 2)):
        state = getattr(agent.optimizer, name).state_dict()["state"]
        ref_state = getattr(ref.optimizer, name).state_dict()["state"]
        assert state.keys() == ref_state.keys()
        for key in state:
            assert float(state[key]["step"]) == float(ref_state[key]["step"]) == count
            torch.testing.assert_close(state[key]["exp_avg"], ref_state[key]["exp_avg"], rtol=1e-5, atol=1e-7)


def test_td3s_compiled_step_is_one_graph_on_every_step_of_the_schedule():
    """The schedule's flag is a tensor the graph reads: the due and the skipped steps run one
    compiled graph, and agree with the eager fused step."""
    agent, frames = td3()
    ref, _ = td3()
    compiled, eager = td3_step(agent, compile=True), td3_step(ref)
    graphs = compiled_graph_count()
    for k in range(4):
        a, b = frames[k * B : (k + 1) * B].clone(), frames[k * B : (k + 1) * B].clone()
        torch.manual_seed(k)
        compiled(a)
        torch.manual_seed(k)
        eager(b)
    assert compiled_graph_count() == graphs + 1
    assert agent.optimizer.steps == 4 and float(agent.optimizer.actor.state_dict()["state"][0]["step"]) == 2


def test_a_td3_batch_the_loss_refuses_leaves_the_schedule_where_it_was():
    agent, frames = td3()
    step = td3_step(agent)
    step(frames[:B].clone())
    with pytest.raises(KeyError, match="observation"):
        step(frames[B : 2 * B].exclude("observation"))
    assert agent.optimizer.steps == 1  # the refused step is not counted: the next is still step 2
    actor = list(agent.loss.loss_module.actor_network_params.values(True, True))
    before = [p.clone() for p in actor]
    step(frames[B : 2 * B].clone())
    assert agent.optimizer.steps == 2 and any(
        not torch.equal(p, q) for p, q in zip(actor, before, strict=True)
    )


def test_guards_tensors_refuses_a_param_group_added_to_an_adam_it_runs():
    """compile.guards=tensors holds each Adam's own list of groups: a group added after the first
    call is refused, naming it, and the step runs again once it is taken out."""
    loss, optimizer = dqn()
    step = FusedStep(loss, optimizer, ("loss",), grad_clip=1.0, guards="tensors")
    step(batch(0))
    optimizer.add_param_group({"params": [torch.zeros(1, requires_grad=True)]})
    with pytest.raises(TracedValueChanged, match=r"FusedStep\['groups'\]\[0\] held 1 items .* holds 2 now"):
        step(batch(1))
    optimizer.param_groups.pop()
    step(batch(1))
    assert float(optimizer.state_dict()["state"][0]["step"]) == 2


def test_a_td3_schedule_over_another_optimiser_keeps_gradient_step():
    """fusable() looks inside TD3's DelayedPolicyUpdates: with an SGD actor the fused step does
    not run it, so the trainers' learner_step falls back to GradientStep."""
    agent, _ = td3()
    assert fusable(agent.optimizer)
    params = [p for group in agent.optimizer.actor.param_groups for p in group["params"]]
    agent.optimizer.actor = torch.optim.SGD(params, lr=1e-3)
    assert not fusable(agent.optimizer)
    assert type(learner_step(agent, compile=True)).__name__ == "GradientStep"
