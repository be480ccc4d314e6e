"""FrameCollector gives TorchRL's ``Collector`` batches (issue #45, item 3).

The reference is TorchRL's own ``Collector`` run beside it: the same env kind built with the same
seed, the same exploration policy, torch's RNG seeded alike before each is built. Every key must
then agree value for value, over the uniform warm-up, the exploring frames (DQN's annealed
epsilon-greedy and DDPG's OU process, whose state the carried step keeps, each through the
plain-tensor ``act`` and through the TensorDict policy) and many episode ends. Then: the carried step and
counters, checkpointed through ``EnvState``, resume the same frames; the envs and runs it cannot
step are refused with the reason, nothing changed.
"""

from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import CatFrames, Compose, GymEnv, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import OrnsteinUhlenbeckProcessModule, TanhModule

from tests.integration.helpers import scalars
from torchrl_impper._torchrl_compat import compiled_graph_count
from torchrl_impper.envs import make_env
from torchrl_impper.objectives import ImpPERLoss
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import AGENTS, build
from torchrl_impper.trainers.checkpoints import EnvState
from torchrl_impper.trainers.ddpg import OrnsteinUhlenbeckAct
from torchrl_impper.trainers.frame_collector import FrameCollector
from torchrl_impper.trainers.run import Run

FRAMES, PER_BATCH, RANDOM = 1200, 10, 100


RUNS = {  # the overrides, and whether FrameCollector is given the agent's act
    "cartpole": (["env=cartpole", "algo.eps_frames=600"], True),
    "acrobot": (["env=acrobot", "algo.eps_frames=600"], True),
    "mountaincar": (["env=mountaincar", "algo.eps_frames=600"], True),
    "cartpole, the TensorDict policy": (["env=cartpole", "algo.eps_frames=600"], False),
    "inverted pendulum, DDPG": (["experiment=small_ddpg", "algo.noise_frames=600"], True),
    "inverted pendulum, DDPG, the TensorDict policy": (
        ["experiment=small_ddpg", "algo.noise_frames=600"],
        False,
    ),
    # the paper's unannealed OU process at a sigma that takes noised 6-D actions past the bounds
    "walker2d, DDPG": (
        ["experiment=paper_mujoco", "env=walker2d", "algo.hidden=[32,32]", "algo.ou_sigma=30"],
        True,
    ),
}
# the policy's outputs an act does not return (DQN's; DDPG's act returns its "param")
NOT_RETURNED = {"dqn": {"action_value", "chosen_action_value"}, "ddpg": set()}


def agent_and_env(overrides: list[str]):
    """The trainers' agent, its act eager (``compile.compile=false``): the one bit for bit with
    TorchRL's modules (the compiled act is tested against it below)."""
    cfg = compose_job([*overrides, "compile.compile=false"])
    torch.manual_seed(0)
    env = make_env(cfg.env, seed=0)
    return AGENTS[cfg.algo.name](cfg, env, ImpPERLoss), env


def collect(make_collector, run: str) -> torch.Tensor:
    agent, env = agent_and_env(RUNS[run][0])
    if not RUNS[run][1]:
        agent.act = None
    torch.manual_seed(1)  # before building: both draw from it as they are built
    collector = make_collector(agent, env)
    batches = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):  # each collector explores regardless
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
        env,
        agent.policy,
        act=agent.act,
        frames_per_batch=PER_BATCH,
        total_frames=FRAMES,
        init_random_frames=RANDOM,
    )


@pytest.mark.parametrize("run", list(RUNS))
def test_the_batches_are_torchrls(run):
    ours, theirs = collect(frame_collector, run), collect(torchrl_collector, run)
    assert ours.batch_size == theirs.batch_size == torch.Size([FRAMES])
    # with act, the policy's outputs it does not return (no loss reads them, the storage drops them) aside
    extra = NOT_RETURNED["ddpg" if "DDPG" in run else "dqn"] if RUNS[run][1] else set()
    assert set(theirs.keys(True, True)) - set(ours.keys(True, True)) == extra
    assert set(ours.keys(True, True)) <= set(theirs.keys(True, True))
    for key in ours.keys(True, True):
        assert ours[key].dtype == theirs[key].dtype, key
        assert torch.equal(ours[key], theirs[key]), key
    assert ours["next", "done"].sum() >= (5 if "cartpole" in run else 1)  # episodes did end
    assert len(ours["action"][RANDOM:].unique(dim=0)) > 1  # the policy's frames are not one action
    if "walker2d" in run:  # the clamp into the bounds ran: some noised action reached them
        assert (ours["action"][RANDOM:].abs() == 1).any()


def test_the_policy_is_argmax_q_at_eps_zero_and_uniform_at_one():
    agent, env = agent_and_env(RUNS["cartpole"][0])
    network, explore = agent.greedy_policy.module[0].module, agent.policy[1]
    observations = torch.randn(200, 4)
    explore.eps.fill_(0.0)
    with torch.no_grad():
        chosen = torch.stack([agent.act(o, TensorDict(), False)[0] for o in observations])
        assert torch.equal(chosen, network(observations).argmax(-1))
        explore.eps.fill_(1.0)
        torch.manual_seed(0)
        uniform = torch.stack([agent.act(observations[0], TensorDict(), False)[0] for _ in range(2000)])
    # both actions of CartPole about equally often: binomial(2000, 1/2) within 5 standard deviations
    assert abs(int((uniform == 1).sum()) - 1000) < 5 * (2000 * 0.25) ** 0.5


@pytest.mark.parametrize(
    "saved_by", [frame_collector, torchrl_collector], ids=["FrameCollector", "Collector"]
)
@pytest.mark.parametrize(
    "run", ["cartpole", "inverted pendulum, DDPG", "inverted pendulum, DDPG, the TensorDict policy"]
)
def test_a_checkpointed_collector_resumes_the_same_frames(run, saved_by):
    """A FrameCollector resumed from a checkpoint goes on with the frames the saved collector
    would have given next: its own checkpoint, and TorchRL's Collector's (a run checkpointed
    before FrameCollector became the default, resumed on it)."""
    overrides = RUNS[run][0]
    agent, env = agent_and_env(overrides)
    if not RUNS[run][1]:
        agent.act = None
    torch.manual_seed(1)
    collector = saved_by(agent, env)
    batches = iter(collector)
    for _ in range(37):  # mid-episode, past the warm-up (the OU process under way)
        agent.exploration_step(len(next(batches)))
    # a snapshot, as a checkpoint on disk is (TorchRL's state holds its live carried TensorDict)
    saved = copy.deepcopy(
        (
            collector.state_dict(),
            EnvState(collector).state_dict(),
            torch.get_rng_state(),
            agent.policy.state_dict(),
        )
    )
    expected = torch.cat([next(batches) for _ in range(30)])

    other_agent, other_env = agent_and_env(overrides)
    other_env.set_seed(123)  # another episode under way: the state must replace it
    resumed = frame_collector(other_agent, other_env)
    resumed.load_state_dict(saved[0])
    EnvState(resumed).load_state_dict(saved[1])
    torch.set_rng_state(saved[2])
    other_agent.policy.load_state_dict(saved[3])
    got = torch.cat([next(iter(resumed)) for _ in range(30)])
    for key in got.keys(True, True):
        assert torch.equal(got[key], expected[key]), key
    assert resumed.state_dict()["frames"] == collector.state_dict()["frames"]


@pytest.mark.parametrize("algo", [[], ["experiment=small_ddpg"]], ids=["DQN", "DDPG"])
def test_a_default_run_is_the_run_torchrls_collector_gives(tmp_path, algo):
    """The trainer, end to end: every logged metric of a short run (warm-up, learning, episode
    returns, evaluation) is the same with ``collector.kind=auto`` (the agent's act) and
    ``collector.kind=torchrl``."""
    logs = {}
    for kind in ("auto", "torchrl"):
        cfg = compose_job(["debug=smoke", *algo, f"collector.kind={kind}"])
        trainer = Run(cfg, tmp_path / kind)
        trainer.train()
        trainer.close()
        logs[kind] = {
            k: v for k, v in scalars(tmp_path / kind).items() if not k.startswith(("time/", "memory/"))
        }
    assert any(k.startswith("train/loss") for k in logs["auto"]) and "train/episode_return" in logs["auto"]
    assert logs["auto"] == logs["torchrl"]


def test_envs_it_cannot_step_are_refused_with_the_reason():
    policy = lambda td: td  # noqa: E731  (never called: the refusal comes first)
    cases = {
        "categorical actions": (
            TransformedEnv(
                GymEnv("CartPole-v1", categorical_action_encoding=True),
                Compose(InitTracker(), RewardSum(), StepCounter()),
            ),
            "one-hot or bounded actions, not Categorical",
        ),
        "a bare GymEnv": (GymEnv("CartPole-v1"), "TransformedEnv"),
        "CatFrames": (
            TransformedEnv(GymEnv("CartPole-v1"), CatFrames(N=2, dim=-1, in_keys=["observation"])),
            "CatFrames",
        ),
    }
    for env, words in cases.values():
        with pytest.raises(ValueError, match=words):
            FrameCollector(env, policy, frames_per_batch=1, total_frames=10)
    agent, env = agent_and_env(RUNS["cartpole"][0])
    with pytest.raises(ValueError, match="frames_per_batch must be a positive int, got 0"):
        FrameCollector(env, agent.policy, frames_per_batch=0, total_frames=10)
    ddpg, pendulum = agent_and_env(RUNS["inverted pendulum, DDPG"][0])
    with pytest.raises(
        ValueError, match=r"act \(EpsilonGreedyAct\) returns an action's index, and .* continuous"
    ):
        FrameCollector(pendulum, ddpg.policy, act=agent.act, frames_per_batch=1, total_frames=10)
    with pytest.raises(
        ValueError, match=r"act \(OrnsteinUhlenbeckAct\) returns a continuous action, and .* discrete"
    ):
        FrameCollector(env, agent.policy, act=ddpg.act, frames_per_batch=1, total_frames=10)
    FrameCollector(
        env, agent.policy, act=agent.act, frames_per_batch=1, total_frames=10
    )  # the next valid call


def test_the_trainer_picks_it_where_the_run_allows_and_refuses_kind_frames_elsewhere():
    smoke = ["debug=smoke"]
    for overrides in (smoke, [*smoke, "experiment=small_ddpg"]):
        assert isinstance(build(compose_job(overrides)).collection.collector, FrameCollector)
    assert isinstance(build(compose_job([*smoke, "collector.kind=torchrl"])).collection.collector, Collector)
    minatar = [*smoke, "env=minatar_breakout"]
    assert isinstance(build(compose_job(minatar)).collection.collector, Collector)  # auto: its transforms
    with pytest.raises(ValueError, match="collector.kind=frames: FrameCollector cannot step env=MinAtar"):
        build(compose_job([*minatar, "collector.kind=frames"]))


def test_the_ddpg_act_refuses_modules_whose_arithmetic_it_does_not_do():
    """An OU module built with safe=False does not clamp, and TanhModule(clamp=True) clamps the
    squash: OrnsteinUhlenbeckAct does neither, so it refuses them, naming the way out."""
    ddpg, _ = agent_and_env(RUNS["inverted pendulum, DDPG"][0])
    actor, noise = ddpg.policy[0], ddpg.policy[1]
    OrnsteinUhlenbeckAct(actor, noise)  # the trainers' own modules
    unsafe = OrnsteinUhlenbeckProcessModule(noise.spec["action"], safe=False)
    with pytest.raises(ValueError, match=r"safe=False\): call the TensorDict policy"):
        OrnsteinUhlenbeckAct(actor, unsafe)
    clamped = copy.deepcopy(actor)
    clamped.module[1] = TanhModule(
        in_keys=["param"], out_keys=["action"], spec=noise.spec["action"], clamp=True
    )
    with pytest.raises(ValueError, match=r"clamp=False"):
        OrnsteinUhlenbeckAct(clamped, noise)


def test_the_compiled_ddpg_act_is_the_eager_one_in_one_graph():
    """The trainers' compiled run builds the act compiled: over 300 frames of Walker2d
    observations, episode starts among them, with the same draws, its actions, ``param`` and
    carried OU state are the eager act's up to float rounding, and it is one graph."""
    overrides = ["experiment=paper_mujoco", "env=walker2d", "algo.hidden=[32,32]"]
    eager, env = agent_and_env(overrides)
    compiled = AGENTS["ddpg"](compose_job(overrides), env, ImpPERLoss)
    compiled.loss.load_state_dict(eager.loss.state_dict())  # the same networks
    assert compiled.act.compiled and not eager.act.compiled
    observations = env.rollout(300, break_when_any_done=False)["observation"]
    states = (TensorDict(), TensorDict())
    graphs = compiled_graph_count()
    with torch.no_grad():
        for t, observation in enumerate(observations):
            outputs = []
            for agent, state in zip((eager, compiled), states, strict=True):
                torch.manual_seed(t)
                outputs.append(agent.act(observation, state, t % 100 == 0))
            (want, want_out), (got, got_out) = outputs
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(got_out["param"], want_out["param"], rtol=1e-5, atol=1e-6)
    assert compiled_graph_count() == graphs + 1
    torch.testing.assert_close(states[1]["_ou_prev_noise"], states[0]["_ou_prev_noise"], rtol=1e-5, atol=1e-6)
    assert torch.equal(states[1]["_ou_steps"], states[0]["_ou_steps"])
