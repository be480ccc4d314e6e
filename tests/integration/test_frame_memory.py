"""The trainer with the frame memory (``replay.memory=frames``, the default for image envs): every
replay scheme on Pong and MinAtar Breakout, an exact resume, the float path for comparison, and
the memory in a Ray actor with two collector workers writing interleaved batches."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import ray
import torch

from tests.integration.helpers import MEASURED, REPLAY_SCHEMES, compose_config, scalars
from tests.integration.test_resume import train_in_process
from torchrl_impper import GatherStorage
from torchrl_impper.train import run
from torchrl_impper.trainers.run import Run

pytestmark = pytest.mark.slow  # every test here takes seconds (CONTRIBUTING.md, tiers)

SMOKE = ["debug=smoke", "eval.max_steps=100"]
ENVS = {"pong": ["env=pong", "replay.capacity=200"], "minatar_breakout": ["env=minatar_breakout"]}


def train(run_dir: Path, *overrides: str, stop_at: int | None = None) -> Run:
    """600 frames in this process (``test_resume``'s preset), stopped at ``stop_at`` as SIGTERM would."""
    return train_in_process(run_dir, "eval.max_steps=100", *overrides, stop_at=stop_at)


def storage_folder(run_dir: Path) -> Path:
    """The replay storage of the run's newest checkpoint."""
    checkpoint = max((run_dir / "checkpoints").iterdir())
    return next((checkpoint / "components").glob("*-replay")) / "storage"


def finite_losses(run_dir: Path) -> None:
    losses = scalars(run_dir)["train/loss"]
    assert losses and all(math.isfinite(v) for _, v in losses)


@pytest.mark.parametrize("env", sorted(ENVS))
@pytest.mark.parametrize("replay", REPLAY_SCHEMES)
def test_every_scheme_trains_on_the_frame_memory(replay, env, tmp_path):
    assert run(compose_config(*SMOKE, f"replay={replay}", *ENVS[env]), tmp_path)["frames"] == 400
    finite_losses(tmp_path)
    assert (storage_folder(tmp_path) / "frame_storage.json").exists()  # the FrameStorage wrote it
    rss = scalars(tmp_path)["memory/rss_bytes"]  # logged every logger.every_frames
    assert len(rss) == 4 and all(value > 1e8 for _, value in rss)


def test_a_stopped_minatar_run_resumes_exactly(tmp_path):
    straight = train(tmp_path / "straight", *ENVS["minatar_breakout"])
    train(tmp_path / "interrupted", *ENVS["minatar_breakout"], stop_at=400)
    resumed = train(tmp_path / "interrupted", *ENVS["minatar_breakout"], "resume=true")
    assert resumed.counters.frames == 600

    def rows(run_dir):
        return {k: set(v) for k, v in scalars(run_dir).items() if not k.startswith(MEASURED)}

    assert rows(tmp_path / "interrupted") == rows(tmp_path / "straight")
    index = torch.arange(len(straight.replay))
    a, b = straight.replay.storage.get(index), resumed.replay.storage.get(index)
    assert (a == b).all()


def test_the_float_path_stays_selectable_and_its_checkpoint_is_larger(tmp_path):
    frames = train(tmp_path / "frames", *ENVS["minatar_breakout"])
    floats = train(tmp_path / "float", *ENVS["minatar_breakout"], "replay.memory=float")
    assert type(floats.replay.storage) is GatherStorage  # replay.storage's node, not the frame memory
    index = torch.arange(len(frames.replay))
    want, got = floats.replay.storage.get(index), frames.replay.storage.get(index)
    for key in ("observation", ("next", "observation")):
        assert torch.equal(want[key], got[key])  # the same run, the same stacks

    def storage_bytes(trainer):
        return sum(
            path.stat().st_size for path in storage_folder(trainer.run_dir).rglob("*") if path.is_file()
        )

    assert storage_bytes(floats) > 3 * storage_bytes(frames)


@pytest.fixture
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.xdist_group("ray")  # one local Ray at a time (tests/conftest.py)
def test_the_memory_in_a_ray_actor_with_two_interleaved_writers(local_ray, tmp_path):
    cfg = compose_config(
        *SMOKE,
        *ENVS["minatar_breakout"],
        "collector.backend=ray",
        "collector.num_workers=2",
        "replay.backend=ray",
        "ray.log_to_driver=false",
    )
    trainer = Run(cfg, tmp_path)
    try:
        assert trainer.train()["frames"] == 400
        assert trainer.replay.write_count == 400 and len(trainer.replay) == 300
        batch = trainer.replay.storage.get(torch.arange(300))
        assert batch["observation"].shape == (300, 4, 10, 10)
        assert set(batch["observation"].unique().tolist()) <= {0.0, 1.0}
    finally:
        trainer.close()
    finite_losses(tmp_path)
    assert (storage_folder(tmp_path) / "frame_storage.json").exists()
