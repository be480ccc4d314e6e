"""n-step returns (``replay.n_steps``) and several environments (``collector.num_envs``) in the
trainer: what the memory stores (the targets themselves: test_n_step_targets.py)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import MultiStepTransform

from tests.integration.helpers import compose_config
from torchrl_impper.train import run
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.checkpoints import checkpoint_components
from torchrl_impper.trainers.config import validate

GAMMA = 0.99


def filled_parts(*overrides: str, batches: int = 12):
    cfg = compose_config("debug=smoke", "replay=impper", f"algo.gamma={GAMMA}", *overrides)
    parts = build(cfg)
    raw = []
    for data in parts.collection.batches():
        raw.append(data.clone())
        parts.replay.extend(data)
        if len(raw) == batches:
            break
    return cfg, parts, raw


def test_n_steps_1_adds_no_transform():
    _, parts, _ = filled_parts("replay.n_steps=1", batches=1)
    assert not any(isinstance(t, MultiStepTransform) for t in parts.replay.transform)
    parts.close()


def test_the_memory_stores_n_step_transitions():
    _, parts, raw = filled_parts("replay.n_steps=3")
    frames = torch.cat([d.reshape(-1) for d in raw])  # one env: consecutive frames
    stored = parts.replay.storage[: len(parts.replay)]
    assert len(stored) == len(frames) - 3  # the last 3 wait for their future
    reward, done = frames["next", "reward"].squeeze(-1), frames["next", "done"].squeeze(-1)
    for i in range(len(stored)):
        k, expected = 0, 0.0
        while True:  # discounted sum up to 3 rewards, cut at the episode's end
            expected += GAMMA**k * float(reward[i + k])
            k += 1
            if done[i + k - 1] or k == 3:
                break
        assert int(stored["steps_to_next_obs"][i]) == k
        assert float(stored["next", "reward"][i]) == pytest.approx(expected, rel=1e-6)
        assert torch.equal(stored["next", "observation"][i], frames["next", "observation"][i + k - 1])
    parts.close()


def test_several_envs_are_stored_time_major_and_train(tmp_path):
    _, parts, raw = filled_parts("collector.num_envs=2", batches=3)
    assert raw[0].batch_size == (2, 5)
    stamps = parts.replay.storage[: len(parts.replay)]["timestamp"]
    assert stamps.tolist() == list(range(1, 31))
    stored = parts.replay.storage[: len(parts.replay)]["observation"].reshape(15, 2, -1)
    assert torch.equal(stored[:5], raw[0]["observation"].transpose(0, 1))  # row t: both envs' frame t
    parts.close()
    cfg = compose_config("debug=smoke", "collector.num_envs=2", "replay.n_steps=3")
    assert run(cfg, tmp_path)["frames"] == 400


@pytest.mark.parametrize("env", ["pong", "minatar_breakout"])
def test_several_image_envs_are_refused_with_the_reason_and_the_fix(env):
    kind = compose_config(f"env={env}").env.kind
    with pytest.raises(
        ValueError, match=rf"^collector.num_envs=2 does not build for env.kind={kind} "
    ) as err:
        validate(compose_config(f"env={env}", "collector.num_envs=2"))
    assert "gymnasium ids): use collector.num_envs=1, or collector.backend=ray" in str(err.value)


def test_n_steps_with_ray_workers_is_refused_with_the_reason(tmp_path):
    cfg = compose_config("debug=smoke", "replay.n_steps=3", "collector.backend=ray")
    with pytest.raises(ValueError, match="replay.n_steps=3 needs collector.backend=local"):
        run(cfg, tmp_path)


def test_a_checkpoint_keeps_the_frames_waiting_for_their_future():
    _, parts, raw = filled_parts("replay.n_steps=3", batches=2)
    pending = checkpoint_components(parts)["n_step_frames"].state_dict()["frames"]
    assert torch.equal(pending["observation"], raw[-1]["observation"][-3:])
    _, other, _ = filled_parts("replay.n_steps=3", batches=1)
    checkpoint_components(other)["n_step_frames"].load_state_dict({"frames": pending})
    nxt = next(iter(parts.collection.batches()))
    a, b = parts.replay.extend(nxt.clone()), other.replay.extend(nxt.clone())
    assert len(a) == len(b) == len(nxt)  # the 3 pending frames complete, 3 new ones wait
    for key in ("observation", ("next", "reward"), ("next", "observation"), "steps_to_next_obs"):
        assert torch.equal(parts.replay.storage[a][key], other.replay.storage[b][key]), key
    parts.close()
    other.close()
