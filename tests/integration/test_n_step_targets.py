"""n-step targets from first principles (issue #19), through the trainer's own buffer and losses.

A trajectory of real frames gets hand-set rewards and end flags: a termination, a truncation and,
on Atari, a lost life. For every stored item the target is computed here, in float64, from the
textbook definition and the raw trajectory, never from what the buffer stored:

.. math::

    y_t = \\sum_{i<k} \\gamma^i r_{t+i} + \\gamma^k (1 - \\text{terminated}_{t+k-1})\\, V'(s_{t+k}),

where the window :math:`t..t+k-1` has :math:`k = n` steps or ends at the first step that ends the
episode (done) or, on Atari, the life (``end-of-life``, TorchRL's ``EndOfLifeTransform``: a lost
life or an episode's end, which the DQN loss reads as terminal). :math:`s_{t+k}` is step
:math:`t+k-1`'s next observation and :math:`V'` the algorithm's target value (max / double-DQN
for DQN, :math:`Q'(s, \\mu'(s))` for DDPG, the clipped double-Q of smoothed :math:`\\mu'` for
TD3, the soft value for SAC). The learner's :math:`|Q(s_t, a_t) - y_t|` and the sweep's must both
equal it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.integration.helpers import compose_config
from torchrl_impper import sweep_td_error
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.checkpoints import checkpoint_components

GAMMA, N, T = 0.9, 3, 16
TERMINATED, TRUNCATED, LIFE_LOST = 4, 9, 12  # the steps whose next observation ends something
SEED = 7  # the draws of SAC's next action and TD3's target noise, shared by learner and reference


def trajectory(parts, flags_of) -> TensorDict:
    """``T`` real frames per env (``[num_envs, T]`` or ``[T]``) with hand-set rewards and flags."""
    batches = []
    for data in parts.collection.batches():
        batches.append(data.clone())
        if sum(b.shape[-1] for b in batches) >= T:
            break
    raw = torch.cat(batches, -1)[..., :T]
    rewards = torch.linspace(-1.0, 2.0, raw.numel()).reshape(*raw.shape, 1)
    raw["next", "reward"] = rewards.to(raw["next", "reward"].dtype)
    for key, value in flags_of(raw.shape).items():
        raw["next", key] = value.reshape(*raw.shape, 1)
    return raw


def episode_flags(shape, life: bool = False, offset: int = 0) -> dict[str, torch.Tensor]:
    """A termination and a truncation (and a lost life) at fixed steps, ``offset`` later per env."""
    terminated, truncated, life_lost = (torch.zeros(shape, dtype=torch.bool) for _ in range(3))
    for env in range(shape[0] if len(shape) == 2 else 1):
        row = (env,) if len(shape) == 2 else ()
        terminated[(*row, TERMINATED + env * offset)] = True
        truncated[(*row, TRUNCATED + env * offset)] = True
        life_lost[(*row, LIFE_LOST + env * offset)] = life
    done = terminated | truncated
    flags = {"terminated": terminated, "truncated": truncated, "done": done}
    if life:
        flags["end-of-life"] = life_lost | done
    return flags


def windows(raw: TensorDict, cut_key: str, terminal_key: str):
    """Per stored item, in the buffer's time-major order: ``(t, env, k, R, alive)`` by definition."""
    rewards = raw["next", "reward"].double().squeeze(-1).reshape(-1, T)
    cut = raw["next", cut_key].squeeze(-1).reshape(-1, T)
    terminal = raw["next", terminal_key].squeeze(-1).reshape(-1, T)
    out = []
    for t in range(T - N):  # the last N frames wait for their future
        for env in range(rewards.shape[0]):
            k, ret = 0, 0.0
            while True:
                ret += GAMMA**k * float(rewards[env, t + k])
                k += 1
                if cut[env, t + k - 1] or k == N:
                    break
            out.append((t, env, k, ret, 0.0 if terminal[env, t + k - 1] else 1.0))
    return out


def at(raw: TensorDict, items, step) -> TensorDict:
    """The raw frames of the items (``step(t, k)`` picks the step), time-major like the storage."""
    flat = raw.reshape(-1, T)
    return torch.stack([flat[env, step(t, k)] for t, env, k, _, _ in items]).clone()


def q_values(critic, params, obs: TensorDict) -> torch.Tensor:
    with torch.no_grad(), params.to_module(critic):
        return critic(obs.clone())["state_action_value"].squeeze(-1).double()


def critics(loss, params, obs: TensorDict) -> torch.Tensor:
    """``[num_critics, B]``: each of the stacked critics (TD3, SAC) on ``obs``."""
    return torch.stack([q_values(loss.qvalue_network, params[i], obs) for i in range(params.batch_size[0])])


def dqn_bootstrap(loss, nxt: TensorDict) -> torch.Tensor:
    online, target = loss.value_network_params, loss.target_value_network_params
    with torch.no_grad():
        with target.to_module(loss.value_network):
            q_target = loss.value_network(nxt.clone())["action_value"].double()
        if not loss.double_dqn:
            return q_target.max(-1).values
        with online.to_module(loss.value_network):
            greedy = loss.value_network(nxt.clone())["action_value"].argmax(-1, keepdim=True)
    return q_target.gather(-1, greedy).squeeze(-1)


def dqn_prediction(loss, obs: TensorDict) -> torch.Tensor:
    with torch.no_grad(), loss.value_network_params.to_module(loss.value_network):
        q = loss.value_network(obs.clone())["action_value"].double()
    return (q * obs["action"].double()).sum(-1)[None]


def with_action(obs: TensorDict, action: torch.Tensor) -> TensorDict:
    obs = obs.clone()
    obs["action"] = action
    return obs


def ddpg_bootstrap(loss, nxt: TensorDict) -> torch.Tensor:
    with torch.no_grad(), loss.target_actor_network_params.to_module(loss.actor_network):
        action = loss.actor_network(nxt.clone())["action"]
    return q_values(loss.value_network, loss.target_value_network_params, with_action(nxt, action))


def ddpg_prediction(loss, obs: TensorDict) -> torch.Tensor:
    return q_values(loss.value_network, loss.value_network_params, obs)[None]


def td3_bootstrap(loss, nxt: TensorDict) -> torch.Tensor:
    """Clipped double Q of the smoothed target action; the noise is TD3's first draw."""
    with torch.no_grad(), loss.target_actor_network_params.to_module(loss.actor_network):
        action = loss.actor_network(nxt.clone())["action"]  # deterministic: the draw order holds
    torch.manual_seed(SEED)
    noise = (torch.randn_like(action) * loss.policy_noise).clamp(-loss.noise_clip, loss.noise_clip)
    action = (action + noise).clamp(loss.min_action, loss.max_action)
    return critics(loss, loss.target_qvalue_network_params, with_action(nxt, action)).min(0).values


def td3_prediction(loss, obs: TensorDict) -> torch.Tensor:
    return critics(loss, loss.qvalue_network_params, obs)


def sac_bootstrap(loss, nxt: TensorDict) -> torch.Tensor:
    """Soft value min_i Q'_i(s', a') - alpha log pi(a'|s'), a' ~ pi(s') (SAC's first draw)."""
    torch.manual_seed(SEED)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        with loss.actor_network_params.to_module(loss.actor_network):
            dist = loss.actor_network.get_dist(nxt.clone())
            action = dist.rsample()
            log_prob = dist.log_prob(action).double()
        values = critics(loss, loss.target_qvalue_network_params, with_action(nxt, action))
    return values.min(0).values - float(loss.log_alpha.detach().exp()) * log_prob


def sac_prediction(loss, obs: TensorDict) -> torch.Tensor:
    return critics(loss, loss.qvalue_network_params, obs)


ATARI = ("env=pong", "replay.capacity=70", "collector.init_random_frames=70")
CASES = {  # name: (overrides, flags, bootstrap, prediction)
    "dqn": (("algo.double_dqn=false",), episode_flags, dqn_bootstrap, dqn_prediction),
    "double_dqn": ((), episode_flags, dqn_bootstrap, dqn_prediction),
    "dqn_atari": (
        (*ATARI, "algo.double_dqn=false"),
        lambda shape: episode_flags(shape, life=True),
        dqn_bootstrap,
        dqn_prediction,
    ),
    "double_dqn_atari": (ATARI, lambda shape: episode_flags(shape, life=True), dqn_bootstrap, dqn_prediction),
    "ddpg": (("algo=ddpg", "env=inverted_pendulum"), episode_flags, ddpg_bootstrap, ddpg_prediction),
    "td3": (("algo=td3", "env=inverted_pendulum"), episode_flags, td3_bootstrap, td3_prediction),
    "sac": (("algo=sac", "env=inverted_pendulum"), episode_flags, sac_bootstrap, sac_prediction),
}


def built(*overrides: str):
    cfg = compose_config(
        "debug=smoke", "replay=uniform", f"algo.gamma={GAMMA}", f"replay.n_steps={N}", *overrides
    )
    return build(cfg)


def filled(*overrides: str, flags_of=episode_flags):
    parts = built(*overrides)
    raw = trajectory(parts, flags_of)
    parts.replay.extend(raw.clone())
    return parts, raw


def reference(parts, raw, bootstrap, prediction) -> torch.Tensor:
    """``|Q(s_t, a_t) - y_t|`` per stored item (max over critics), all in float64 but the nets."""
    inner = parts.agent.loss.loss_module
    terminal_key, cut_key = inner.tensor_keys.terminated, inner.tensor_keys.done
    items = windows(raw, cut_key, terminal_key)
    obs = at(raw, items, lambda t, k: t)
    nxt = at(raw, items, lambda t, k: t + k - 1)["next"]
    steps = torch.tensor([k for _, _, k, _, _ in items], dtype=torch.float64)
    ret = torch.tensor([r for _, _, _, r, _ in items], dtype=torch.float64)
    alive = torch.tensor([a for _, _, _, _, a in items], dtype=torch.float64)
    target = ret + GAMMA**steps * alive * bootstrap(inner, nxt)
    return (prediction(inner, obs) - target).abs().max(0).values


@pytest.mark.parametrize("case", list(CASES))
def test_learner_and_sweep_td_errors_equal_the_textbook_n_step_target(case):
    overrides, flags_of, bootstrap, prediction = CASES[case]
    parts, raw = filled(*overrides, flags_of=flags_of)
    loss, replay = parts.agent.loss, parts.replay
    expected = reference(parts, raw, bootstrap, prediction)
    stored = replay.storage[: len(replay)]
    assert len(stored) == len(expected) == T - N
    torch.manual_seed(SEED)
    loss(stored)  # the training pass writes |d| into the batch
    learner = stored[loss.priority_key].reshape(-1).double()
    torch.manual_seed(SEED)
    swept = sweep_td_error(replay, loss.td_error).double()
    torch.testing.assert_close(learner, expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(swept, learner, rtol=0, atol=0)
    parts.close()


def test_several_envs_written_time_major_get_each_envs_own_targets():
    """Two envs whose episodes end at different steps: each item's window and flags are its env's."""
    parts, raw = filled("collector.num_envs=2", flags_of=lambda shape: episode_flags(shape, offset=1))
    assert raw.batch_size == (2, T)
    loss, replay = parts.agent.loss, parts.replay
    expected = reference(parts, raw, dqn_bootstrap, dqn_prediction)
    stored = replay.storage[: len(replay)]
    loss(stored)
    torch.testing.assert_close(stored[loss.priority_key].reshape(-1).double(), expected, rtol=1e-5, atol=1e-5)
    parts.close()


def test_a_resumed_buffer_stores_the_same_flags_for_the_frames_held_back():
    """A checkpoint between two extends, with windows that end at a termination across them."""
    whole, raw = filled()
    before = built()
    before.replay.extend(raw[:TERMINATED].clone())  # items 1-3 wait for the termination at 4
    after = built()
    held = checkpoint_components(before)["n_step_frames"].state_dict()
    checkpoint_components(after)["n_step_frames"].load_state_dict(held)
    after.replay.extend(raw[TERMINATED:].clone())
    expected = whole.replay.storage[: len(whole.replay)]
    resumed = torch.cat([run.replay.storage[: len(run.replay)] for run in (before, after)])
    for key in (("next", "terminated"), ("next", "done"), ("next", "reward"), "steps_to_next_obs"):
        assert torch.equal(resumed[key], expected[key]), key
    assert expected["next", "terminated"].reshape(-1)[TERMINATED - 2 : TERMINATED + 1].all()
    for run in (whole, before, after):
        run.close()


def test_the_upstream_reproduction_in_api_md_prints_what_it_says(capsys):
    """docs/api.md "Upstream defects": TorchRL's default keeps step t's flags, ``done_keys=[]``
    takes step t+k-1's. When TorchRL fixes its default the first line changes: update the note."""
    text = (Path(__file__).parents[2] / "docs" / "api.md").read_text()
    section = text[text.index("### `MultiStepTransform` keeps the done flags") :]
    code = section[section.index("```python\n") + len("```python\n") : section.index("```\n\n")]
    exec(compile(code, "docs/api.md", "exec"), {})
    assert capsys.readouterr().out.splitlines()[-2:] == [
        "[False, False, False, False, True]",
        "[False, False, True, True, True]",
    ]
