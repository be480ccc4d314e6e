"""The soft target update inside the fused step's graph: Polyak's rule
theta' <- theta' + tau (theta - theta') after each step (TD3's on its actor's steps only), equal to
TorchRL's updater stepped after the step, and never run twice by the learner."""

from __future__ import annotations

import dataclasses
import functools

import pytest
import torch

from torchrl_impper import FusedStep, ImpPERLoss
from torchrl_impper._torchrl_compat import compiled_graph_count
from torchrl_impper.envs import make_env
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import AGENTS, build
from torchrl_impper.trainers.fused_step import soft_target
from torchrl_impper.trainers.learner import Learner
from torchrl_impper.trainers.targets import ForeachHardUpdate
from torchrl_impper.trainers.update import learner_step

B, TAU = 8, 0.05


def agent_and_frames(algo: str, **settings):
    """The trainers' agent on InvertedPendulum (small networks) and a batch of the env's own
    random-action frames."""
    overrides = [f"algo={algo}", "env=inverted_pendulum", "algo.hidden=[16,16]", "algo.adam_eps=1e-4"]
    overrides += [f"algo.target_tau={TAU}", *(f"algo.{key}={value}" for key, value in settings.items())]
    cfg = compose_job(overrides)
    torch.manual_seed(0)
    env = make_env(cfg.env, seed=0)
    agent = AGENTS[algo](cfg, env, functools.partial(ImpPERLoss, correction="none"))
    torch.manual_seed(1)
    return agent, env.rollout(B * 6, break_when_any_done=False)


def pairs(agent):
    """(online parameters, their target tensors), in the updater's order."""
    updater = agent.target_updater
    return (updater.updater if hasattr(updater, "updater") else updater).tensor_pairs()


def fused(agent, *, compile: bool = False, target: bool = True) -> FusedStep:
    return FusedStep(
        agent.loss,
        agent.optimizer,
        agent.loss_keys,
        agent.grad_clip,
        target=agent.target_updater if target else None,
        compile=compile,
    )


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_the_graphs_update_is_polyaks_rule_on_the_updates_steps(algo: str) -> None:
    """Four steps: after each, every target is theta' + tau (theta - theta') of its values before
    the step and its source's after it, where the updater runs (DDPG and SAC every step; TD3 at policy
    delay 2, steps 2 and 4), and unchanged elsewhere."""
    agent, frames = agent_and_frames(algo)
    step = fused(agent)
    assert step.updates_target
    sources, targets = pairs(agent)
    for k in range(4):
        before = [t.clone() for t in targets]
        torch.manual_seed(k)  # TD3's target policy smoothing draws noise in the loss
        step(frames[k * B : (k + 1) * B].clone())
        due = algo != "td3" or (k + 1) % 2 == 0
        for source, target, old in zip(sources, targets, before, strict=True):
            want = old + TAU * (source - old) if due else old
            torch.testing.assert_close(target, want, rtol=1e-6, atol=1e-7)
        assert due == any(not torch.equal(t, old) for t, old in zip(targets, before, strict=True)), k


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_it_equals_torchrls_updater_stepped_after_the_step(algo: str) -> None:
    """The same four steps with the updater stepped by the caller after a step without it: the
    targets, the parameters and the schedule agree bit for bit (eager: the same kernels)."""
    ours, frames = agent_and_frames(algo)
    theirs, _ = agent_and_frames(algo)
    in_graph, outside = fused(ours), fused(theirs, target=False)
    assert not outside.updates_target
    for k in range(4):
        for step in (in_graph, outside):
            torch.manual_seed(k)
            step(frames[k * B : (k + 1) * B].clone())
        theirs.target_updater.step()
    states = (agent.loss.state_dict() for agent in (ours, theirs))
    for mine, reference in zip(*(state.values() for state in states), strict=True):
        assert torch.equal(mine, reference)


def test_the_compiled_step_with_the_update_is_one_graph_and_agrees_with_eager() -> None:
    agent, frames = agent_and_frames("ddpg")
    ref, _ = agent_and_frames("ddpg")
    compiled, eager = fused(agent, compile=True), fused(ref)
    graphs = compiled_graph_count()
    for k in range(3):
        compiled(frames[k * B : (k + 1) * B].clone())
        eager(frames[k * B : (k + 1) * B].clone())
    assert compiled_graph_count() == graphs + 1
    for target, want in zip(pairs(agent)[1], pairs(ref)[1], strict=True):
        torch.testing.assert_close(target, want, rtol=1e-5, atol=1e-6)


def test_dqns_hard_copy_stays_with_the_loop() -> None:
    """A hard updater is not run in the graph: the trainers' step says so, and the loop steps it."""
    cfg = compose_job(["algo=dqn", "env=cartpole"])
    agent = AGENTS["dqn"](cfg, make_env(cfg.env, seed=0), functools.partial(ImpPERLoss, correction="none"))
    assert isinstance(agent.target_updater, ForeachHardUpdate)
    assert soft_target(agent.target_updater, agent.optimizer) is None
    step = learner_step(agent, compile=True)
    assert isinstance(step, FusedStep) and not step.updates_target


def test_the_learner_moves_the_targets_once_per_step(tmp_path) -> None:
    """A Learner over a fused step that runs the update: one step moves every target by Polyak's
    rule once (the learner does not step the updater again)."""
    cfg = compose_job(["algo=ddpg", "env=inverted_pendulum", "algo.hidden=[16,16]", f"algo.target_tau={TAU}"])
    parts = build(cfg)
    agent = parts.agent
    parts = dataclasses.replace(parts, update=fused(agent))
    frames = parts.env.rollout(64, break_when_any_done=False)
    parts.replay.extend(frames)
    learner = Learner(parts)
    sources, targets = pairs(agent)
    before = [t.clone() for t in targets]
    learner.step()
    for source, target, old in zip(sources, targets, before, strict=True):
        torch.testing.assert_close(target, old + TAU * (source - old), rtol=1e-6, atol=1e-7)
    parts.close()
