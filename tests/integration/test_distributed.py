"""Ray mode on a private Ray instance (2 CPUs, loopback): the Imp-PER buffer in a TorchRL
``RayReplayBuffer`` actor, two TorchRL Ray collector workers writing into it, the learner
sampling, updating priorities and sweeping through the client; checkpoints, a dead worker, and
the config checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ray
import torch
from torchrl.checkpoint import Checkpoint

from tests.integration.helpers import compose_config, scalars
from torchrl_impper import make_replay_buffer
from torchrl_impper.distributed import INSTALL_HINT, CollectorWorkerError
from torchrl_impper.trainers.config import validate
from torchrl_impper.trainers.run import Run

# every test here starts (or shares) a local Ray: seconds each (CONTRIBUTING.md, tiers)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]  # one local Ray at a time (tests/conftest.py)

RAY = ["collector.backend=ray", "collector.num_workers=2", "replay.backend=ray", "ray.log_to_driver=false"]
# 3,000 CartPole frames, 1,400 updates: a wider margin over twice random play than 2,000 frames
# left (runs differ by the order the two workers' frames arrive in); the memory holds the last
# 2,000, so it wraps
FRAMES, CAPACITY = 3000, 2000
LEARN = [
    "compile.compile=false",  # the compiled learner is tested apart (test_compiled_update.py)
    f"collector.total_frames={FRAMES}",
    "collector.frames_per_batch=20",
    "collector.init_random_frames=200",
    "collector.updates_per_batch=10",
    "algo.lr=2e-3",
    "algo.target_update_every=50",
    "algo.eps_frames=1000",
    "algo.eps_end=0.05",
    f"replay.capacity={CAPACITY}",
    "replay.batch_size=64",
    "replay.refit_every=200",
    "replay.predict_every=20",
    "eval.every_frames=500",
    "eval.episodes=5",
    "eval.max_steps=500",
    "eval.stop_return=null",
    "checkpoint.every_frames=1000",
    "logger.every_frames=500",
    "progress=false",
]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One Ray instance for the module: 2 CPUs (this machine), loopback only, no dashboard."""
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    yield
    ray.shutdown()


def local_copy(cfg, state: dict):
    """A local buffer built from ``cfg`` holding ``state`` (the actor's, or a checkpoint's)."""
    rc = cfg.replay
    rb = make_replay_buffer(
        "impper", rc.capacity, batch_size=rc.batch_size, alpha=rc.alpha, beta=rc.beta, eps=rc.eps
    )
    rb.load_state_dict(state)
    return rb


def replay_only(trainer: Run) -> Checkpoint:
    return Checkpoint(replay=trainer.replay)


def random_return(trainer: Run, episodes: int) -> float:
    """Mean return of uniform-random play on the evaluation environment."""
    env, returns = trainer.eval_env, []
    for episode in range(episodes):
        env.set_seed(1234 + episode)
        returns.append(float(env.rollout(500)["next", "reward"].sum()))
    return sum(returns) / len(returns)


@pytest.mark.slow
def test_distributed_cartpole_two_writers_one_learner(tmp_path):
    cfg = compose_config(*RAY, *LEARN)
    trainer = Run(cfg, tmp_path)
    try:
        result = trainer.train()
        assert result["frames"] == FRAMES

        # the run learns: finite losses, greedy return well above random play
        metrics = scalars(tmp_path)
        assert metrics["train/loss"] and all(math.isfinite(v) for _, v in metrics["train/loss"])
        assert metrics["sweep/exact_sum"] and metrics["sweep/model_rank"]  # sweeps ran in the actor
        best = max(v for _, v in metrics["eval/return"])
        assert best > 2 * random_return(trainer, 5), metrics["eval/return"]

        # two writers, one clock: every stored stamp is distinct and the stamps are the last
        # len(memory) ticks of a clock that counted every frame of both workers
        rb = local_copy(cfg, trainer.replay.state_dict())
        stamps = rb.storage[:]["timestamp"]
        assert rb.writer.clock == FRAMES and len(rb) == CAPACITY
        assert torch.equal(stamps.sort().values, torch.arange(FRAMES - CAPACITY + 1, FRAMES + 1))
        timestamps = rb.sampler.timestamps
        np.testing.assert_array_equal(timestamps.stamps("insertion"), stamps.numpy())
        for source in ("insertion", "last_write"):
            assert timestamps.stamp_sum(source) == int(timestamps.stamps(source).sum())
        assert trainer.replay.sampler.feature_sum() == float(timestamps.stamp_sum("last_write"))

        # the priorities the learner writes are the ones the actor-side sampler holds
        batch = trainer.replay.sample()
        batch["td_error"] = torch.rand(batch.shape[0], generator=torch.Generator().manual_seed(0)) + 0.1
        trainer.replay.update_tensordict_priority(batch)
        held = local_copy(cfg, trainer.replay.state_dict()).sampler
        last = {int(i): float(td) for i, td in zip(batch["index"], batch["td_error"], strict=True)}
        index = torch.tensor(list(last))
        expected = (torch.tensor(list(last.values())) + cfg.replay.eps) ** cfg.replay.alpha
        torch.testing.assert_close(torch.as_tensor(held._sum_tree[index.numpy()]), expected)
        assert held.timestamps.stamps("last_write")[index.numpy()].tolist() == [FRAMES] * len(index)

        # the checkpoint written at the end holds the actor's memory and pushes it back
        before = trainer.replay.state_dict()
        trainer.replay.empty()
        assert len(trainer.replay) == 0
        replay_only(trainer).load(trainer.checkpoints.rotation.latest(), components=["replay"])
        after = trainer.replay.state_dict()
        assert len(trainer.replay) == CAPACITY
        assert torch.equal(
            before["_storage"]["_storage"]["timestamp"], after["_storage"]["_storage"]["timestamp"]
        )
        assert after["_writer"]["_write_count"] == FRAMES
    finally:
        trainer.close()


@pytest.mark.slow
def test_a_dead_worker_is_reported_and_the_buffer_survives(tmp_path):
    cfg = compose_config("debug=smoke", *RAY, "checkpoint.every_frames=0")
    trainer = Run(cfg, tmp_path)

    def kill_worker_after_200_frames(trainer, logs):
        if trainer.counters.frames == 200:
            ray.kill(trainer.collector.remote_collectors[0])

    trainer.on_batch.append(kill_worker_after_200_frames)
    try:
        with pytest.raises(CollectorWorkerError, match="collector worker died .* checkpoint .*resume=true"):
            trainer.train()
        # the actor kept every frame written before the death (and the surviving worker's last)
        kept = len(trainer.replay)
        assert kept in (200, 205)
        checkpoint = trainer.checkpoints.rotation.latest()
        assert int(checkpoint.name.split("-")[1]) == 200
        trainer.replay.empty()
        replay_only(trainer).load(checkpoint, components=["replay"])
        assert len(trainer.replay) == kept
    finally:
        trainer.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        ["collector.backend=ray", "collector.num_workers=2"],  # workers send batches to the learner
        ["replay.backend=ray"],  # a local collector, the learner writes into the actor
        [*RAY, "algo=ddpg", "env=inverted_pendulum"],
    ],
    ids=["ray-collector", "ray-replay", "ddpg"],
)
def test_each_backend_alone_and_ddpg_run(overrides, tmp_path):
    cfg = compose_config("debug=smoke", "ray.log_to_driver=false", *overrides)
    trainer = Run(cfg, tmp_path)
    try:
        assert trainer.train()["frames"] == 400
        assert len(trainer.replay) == 300  # the capacity: every frame reached the memory
        assert trainer.replay.write_count == 400
    finally:
        trainer.close()
    metrics = scalars(tmp_path)
    losses = [key for key in metrics if key in ("train/loss", "train/loss_value")]
    assert losses and all(math.isfinite(v) for key in losses for _, v in metrics[key])
    assert list((tmp_path / "checkpoints").iterdir())


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["collector.backend=slurm"], "collector.backend='slurm' is not one of"),
        (["replay.backend=remote"], "replay.backend='remote' is not one of"),
        (["collector.kind=fast"], "collector.kind='fast' is not one of"),
        (
            ["collector.backend=ray", "collector.kind=frames"],
            "collector.kind=frames steps the env in this process",
        ),
        (["collector.num_workers=2"], "collector.num_workers=2 needs collector.backend=ray"),
        (["collector.backend=ray", "collector.num_workers=0"], "collector.num_workers=0 must be >= 1"),
        (
            ["collector.backend=ray", "collector.num_workers=3"],
            "collector.frames_per_batch=10 must be a multiple of collector.num_workers=3",
        ),
        (
            ["collector.backend=ray", "collector.num_workers=2", "ray.num_cpus=2", "ray.buffer_cpus=1"],
            r"= 3.0 CPUs, more than the 2 of this Ray instance: lower ray.worker_cpus",
        ),
    ],
)
def test_bad_distribution_settings_fail_validation(overrides, match):
    with pytest.raises(ValueError, match=match):
        validate(compose_config(*overrides))


@pytest.mark.parametrize("option", ["collector.backend=ray", "replay.backend=ray"])
def test_without_ray_the_backend_names_the_extra(option, monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else find_spec(name, *a)
    )
    with pytest.raises(ValueError, match=f"^{option} needs Ray, which is not installed: ") as err:
        validate(compose_config(option))
    assert str(err.value).endswith(INSTALL_HINT) and "\n" not in str(err.value)


def test_the_ray_actor_classes_have_one_line_reprs():
    """Ray names an actor's log lines after the first line of its ``repr`` and prints the other
    lines as log output: TorchRL's multi-line reprs of a buffer and a collector came out as
    object dumps in every Ray-mode run (issue #33). The actor classes print one line each."""
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv

    from torchrl_impper.distributed.collector import WorkerCollector
    from torchrl_impper.distributed.replay import ReplayService

    service = make_replay_buffer("impper", 16, batch_size=4, buffer_class=ReplayService)
    assert repr(service) == "ReplayService(ImpPERSampler, capacity=16)"
    assert "\n" in repr(make_replay_buffer("impper", 16, batch_size=4))  # TorchRL's own
    collectors = [
        cls(GymEnv("CartPole-v1"), None, frames_per_batch=4, total_frames=8)
        for cls in (WorkerCollector, Collector)
    ]
    assert repr(collectors[0]) == "WorkerCollector(frames_per_batch=4)"
    assert "\n" in repr(collectors[1])
    for collector in collectors:
        collector.shutdown()
