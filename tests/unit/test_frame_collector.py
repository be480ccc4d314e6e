"""FrameCollector gives TorchRL's ``Collector`` batches (issue #45, item 3).

The reference is TorchRL's own ``Collector`` run beside it: the same env kind built with the same
seed, the same exploration policy, torch's RNG seeded alike before each is built. Every stored key
must then agree value for value, over the uniform warm-up, the annealed epsilon-greedy frames and
many episode ends. Then: the carried step and counters, checkpointed through ``EnvState``, resume
the same frames; the envs and runs it cannot step are refused with the reason, nothing changed.
"""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import CatFrames, GymEnv, StepCounter, TransformedEnv

from torchrl_impper.envs import make_env
from torchrl_impper.objectives import ImpPERLoss
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.checkpoints import EnvState
from torchrl_impper.trainers.dqn import make_dqn_agent
from torchrl_impper.trainers.frame_collector import FrameCollector

FRAMES, PER_BATCH, RANDOM = 1200, 10, 100


def agent_and_env(env_group: str, eps_frames: int = 600):
    cfg = compose_job([f"env={env_group}", f"algo.eps_frames={eps_frames}"])
    torch.manual_seed(0)
    env = make_env(cfg.env, seed=0)
    return make_dqn_agent(cfg, env, ImpPERLoss), env


def collect(make_collector, env_group: str) -> torch.Tensor:
    agent, env = agent_and_env(env_group)
    torch.manual_seed(1)  # before building: both draw from it as they are built
    collector = make_collector(agent, env)
    batches = []
    for batch in collector:
        batches.append(batch)
        agent.exploration_step(batch.numel())
    return torch.cat(batches)


def torchrl_collector(agent, env) -> Collector:
    return Collector(
        env,
        agent.policy,
        frames_per_batch=PER_BATCH,
        total_frames=FRAMES,
        init_random_frames=RANDOM,
        storing_device="cpu",
        auto_register_policy_transforms=False,
    )


def frame_collector(agent, env) -> FrameCollector:
    return FrameCollector(
        env, agent.act, frames_per_batch=PER_BATCH, total_frames=FRAMES, init_random_frames=RANDOM
    )


@pytest.mark.parametrize("env_group", ["cartpole", "acrobot", "mountaincar"])
def test_the_batches_are_torchrls(env_group):
    ours, theirs = collect(frame_collector, env_group), collect(torchrl_collector, env_group)
    assert ours.batch_size == theirs.batch_size == torch.Size([FRAMES])
    # the policy's extra outputs (no loss reads them, the trainers' storage drops them) aside
    assert set(theirs.keys(True, True)) - set(ours.keys(True, True)) == {
        "action_value",
        "chosen_action_value",
    }
    for key in ours.keys(True, True):
        assert ours[key].dtype == theirs[key].dtype, key
        assert torch.equal(ours[key], theirs[key]), key
    assert ours["next", "done"].sum() >= (5 if env_group == "cartpole" else 1)  # episodes did end
    greedy = ours["action"][RANDOM:].argmax(-1)
    assert len(greedy.unique()) > 1  # the policy's frames are not one constant action


def test_the_policy_is_argmax_q_at_eps_zero_and_uniform_at_one():
    agent, env = agent_and_env("cartpole")
    network, explore = agent.greedy_policy.module[0].module, agent.policy[1]
    observations = torch.randn(200, 4)
    explore.eps.fill_(0.0)
    with torch.no_grad():
        chosen = torch.stack([agent.act(o) for o in observations])
        assert torch.equal(chosen, network(observations).argmax(-1))
        explore.eps.fill_(1.0)
        torch.manual_seed(0)
        uniform = torch.stack([agent.act(observations[0]) for _ in range(2000)])
    # both actions of CartPole about equally often: binomial(2000, 1/2) within 5 standard deviations
    assert abs(int((uniform == 1).sum()) - 1000) < 5 * (2000 * 0.25) ** 0.5


def test_a_checkpointed_collector_resumes_the_same_frames():
    agent, env = agent_and_env("cartpole")
    torch.manual_seed(1)
    collector = frame_collector(agent, env)
    batches = iter(collector)
    for _ in range(37):  # mid-episode, past the warm-up
        agent.exploration_step(len(next(batches)))
    saved = (
        collector.state_dict(),
        EnvState(collector).state_dict(),
        torch.get_rng_state(),
        agent.policy.state_dict(),
    )
    expected = torch.cat([next(batches) for _ in range(30)])

    other_agent, other_env = agent_and_env("cartpole")
    other_env.set_seed(123)  # another episode under way: the state must replace it
    resumed = frame_collector(other_agent, other_env)
    resumed.load_state_dict(saved[0])
    EnvState(resumed).load_state_dict(saved[1])
    torch.set_rng_state(saved[2])
    other_agent.policy.load_state_dict(saved[3])
    got = torch.cat([next(iter(resumed)) for _ in range(30)])
    for key in expected.keys(True, True):
        assert torch.equal(got[key], expected[key]), key
    assert resumed.state_dict()["frames"] == collector.state_dict()["frames"]


def test_envs_it_cannot_step_are_refused_with_the_reason():
    act = lambda observation: torch.tensor(0)  # noqa: E731
    cases = {
        "Pendulum-v1": (TransformedEnv(GymEnv("Pendulum-v1"), StepCounter()), "one-hot"),
        "a bare GymEnv": (GymEnv("CartPole-v1"), "TransformedEnv"),
        "CatFrames": (
            TransformedEnv(GymEnv("CartPole-v1"), CatFrames(N=2, dim=-1, in_keys=["observation"])),
            "CatFrames",
        ),
    }
    for env, words in cases.values():
        with pytest.raises(ValueError, match=words):
            FrameCollector(env, act, frames_per_batch=1, total_frames=10)
    _, env = agent_and_env("cartpole")
    with pytest.raises(ValueError, match="frames_per_batch must be a positive int, got 0"):
        FrameCollector(env, act, frames_per_batch=0, total_frames=10)


def test_the_trainer_picks_it_where_the_run_allows_and_refuses_kind_frames_elsewhere():
    smoke = ["debug=smoke"]
    assert isinstance(build(compose_job(smoke)).collection.collector, FrameCollector)
    assert isinstance(build(compose_job([*smoke, "collector.kind=torchrl"])).collection.collector, Collector)
    ddpg = [*smoke, "experiment=small_ddpg"]
    assert isinstance(build(compose_job(ddpg)).collection.collector, Collector)  # auto: no DDPG act
    with pytest.raises(ValueError, match="collector.kind=frames: algo=ddpg has no plain-tensor policy"):
        build(compose_job([*ddpg, "collector.kind=frames"]))
