"""The streamed greedy evaluation (issue #46): each episode is the episode ``env.rollout`` ran before
(the same return, steps and use of the global RNG, for CartPole, a MuJoCo task and an Atari game,
ended by a done and by the cap), ``Run.evaluate`` is the rollout-based mean under the
reseeding rule, and its peak memory does not grow with the episode's length."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from tests.integration.helpers import compose_config
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.evaluation import EvaluationStopped, greedy_episode
from torchrl_impper.trainers.run import Run

ROOT = Path(__file__).resolve().parents[2]
# (overrides, caps): an untrained greedy policy drops CartPole's pole and InvertedPendulum's in
# about ten steps (a done), so the larger cap ends by a done and the smaller by the cap; on Pong it
# loses points (a non-zero return) and every episode ends at the cap
TASKS = [
    pytest.param(("env=cartpole",), (500, 4), id="cartpole"),
    pytest.param(("algo=ddpg", "env=inverted_pendulum"), (1000, 3), id="inverted_pendulum"),
    pytest.param(("env=pong",), (130,), id="pong", marks=pytest.mark.slow),
]


@torch.no_grad()
def rollout_episode(env, policy, max_steps: int) -> tuple[float, int]:
    """The evaluation episode as ``Run.evaluate`` ran it before: its return and steps."""
    rollout = env.rollout(max_steps, policy, auto_cast_to_device=True)
    return float(rollout["next", "episode_reward"][-1]), rollout.shape[-1]


@pytest.mark.parametrize(("overrides", "caps"), TASKS)
def test_a_streamed_episode_is_the_rollouts_episode(overrides, caps):
    parts = build(compose_config("debug=smoke", *overrides))
    env, policy = parts.eval_env, parts.agent.greedy_policy
    ends = set()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for seed in (11, 12):
            for cap in caps:
                rng = torch.get_rng_state()
                env.set_seed(seed)
                expected = rollout_episode(env, policy, cap)
                rng_after = torch.get_rng_state()
                torch.set_rng_state(rng)
                env.set_seed(seed)
                with torch.no_grad():
                    episode = greedy_episode(env, policy, cap, parts.device)
                assert (episode.reward, episode.steps) == expected
                assert torch.equal(torch.get_rng_state(), rng_after)  # Atari's no-ops: the same draws
                ends.add("cap" if episode.steps == cap else "done")
    parts.close()
    assert ends == ({"cap", "done"} if len(caps) == 2 else {"cap"})
    if "env=pong" in overrides:
        assert episode.reward < 0


def test_evaluate_is_the_rollout_mean_under_the_reseeding_rule(tmp_path):
    trainer = Run(compose_config("debug=smoke", "eval.episodes=3"), tmp_path)
    cfg, env, policy = trainer.cfg, trainer.eval_env, trainer.agent.greedy_policy
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = []
        for k in (1, 2):
            env.set_seed(cfg.seed + cfg.eval.reseed_stride * k)
            returns = [rollout_episode(env, policy, cfg.eval.max_steps)[0] for _ in range(cfg.eval.episodes)]
            expected.append(sum(returns) / len(returns))
    assert [trainer.evaluate(), trainer.evaluate()] == expected
    assert trainer.counters.evaluations == 2
    trainer.close()


def test_a_stop_between_two_steps_drops_the_evaluation_as_it_was_before(tmp_path):
    """The stop check runs before each step: a stop set during the third step of the second episode
    ends the evaluation there, with the evaluation count and the global RNG as before it."""
    trainer = Run(compose_config("debug=smoke", "eval.episodes=3"), tmp_path)
    env = trainer.eval_env
    env.set_seed(trainer.cfg.seed + trainer.cfg.eval.reseed_stride)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        first = greedy_episode(env, trainer.agent.greedy_policy, 500, trainer.device).steps
    taken, step = itertools.count(1), env.step

    def step_drawing_then_stop(td):  # an env drawing from the global RNG, as Atari's no-ops do
        torch.rand(1)
        if next(taken) == first + 3:
            trainer.request_stop(signal.SIGTERM)
        return step(td)

    env.step = step_drawing_then_stop
    rng = torch.get_rng_state()
    with pytest.raises(EvaluationStopped) as stopped:
        trainer.evaluate()
    assert (stopped.value.episodes, stopped.value.steps) == (1, 3)
    assert str(stopped.value) == "1 whole episodes and 3 steps of the next"
    assert trainer.counters.evaluations == 0 and torch.equal(torch.get_rng_state(), rng)
    trainer.close()


def test_an_episode_needs_a_step():
    parts = build(compose_config("debug=smoke"))
    with pytest.raises(ValueError, match="an evaluation episode needs max_steps >= 1, got max_steps=0"):
        greedy_episode(parts.eval_env, parts.agent.greedy_policy, 0, parts.device)
    parts.close()


def peak_run(way: str, steps: int) -> dict:
    """``scripts/benchmarks/eval_memory.py``'s run of one ``steps``-step evaluation episode ``way`` on the
    paper's Atari preset (Breakout), in a fresh process: its peak RSS (``peak_mb``), its return
    and, for ``rollout``, its steps."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "benchmarks" / "eval_memory.py"), "--one", way, str(steps)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_evaluations_peak_memory_does_not_grow_with_the_episode():
    """From a 100- to a 700-step episode the rollout's peak grows by about 200 MB (two 4x84x84
    float stacks a step, 344 KB); the trainer's evaluation's by much less than 50 MB."""
    short, long = peak_run("rollout", 100), peak_run("rollout", 700)
    assert long["steps"] == 700  # the untrained policy never launches the ball: the cap ends it
    assert long["peak_mb"] - short["peak_mb"] > 150  # the measurement sees the trajectory
    short, long = peak_run("evaluate", 100), peak_run("evaluate", 700)
    assert long["return"] == short["return"] == 0.0
    assert long["peak_mb"] - short["peak_mb"] < 50
