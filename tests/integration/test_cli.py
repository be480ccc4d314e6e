"""CLI smoke runs (debug preset), a 2 x 2 sweep, Pong, one-line errors for bad input, and full
tracebacks for errors raised while training."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.helpers import REPLAY_SCHEMES, cli, compose_config, scalars
from torchrl_impper.train import run
from torchrl_impper.trainers.run import Run

TASKS = {"dqn": "cartpole", **dict.fromkeys(("ddpg", "td3", "sac"), "inverted_pendulum")}


def assert_finite_metrics(run_dir: Path) -> dict:
    metrics = scalars(run_dir)
    losses = ("train/loss", "train/loss_value", "train/loss_qvalue", "train/loss_actor", "train/loss_alpha")
    loss_keys = [k for k in metrics if k in losses]
    assert loss_keys, sorted(metrics)
    for key in loss_keys:
        assert all(math.isfinite(v) for _, v in metrics[key]), key
    assert metrics["eval/return"]
    return metrics


@pytest.mark.slow
@pytest.mark.parametrize("replay", REPLAY_SCHEMES)
@pytest.mark.parametrize("algo", sorted(TASKS))
def test_smoke_run_every_algo_and_replay(algo, replay, tmp_path):
    cfg = compose_config("debug=smoke", f"algo={algo}", f"env={TASKS[algo]}", f"replay={replay}")
    result = run(cfg, tmp_path)
    assert result["frames"] == 400
    metrics = assert_finite_metrics(tmp_path)
    if replay == "impper":
        assert metrics["sweep/exact_sum"] and metrics["impper/predicted_sum"]
        learning = [v for frame, v in metrics["impper/fallback"] if frame > cfg.collector.init_random_frames]
        assert learning and all(v == 0.0 for v in learning)  # the first sweep came with learning
    assert (tmp_path / "config_resolved.yaml").exists()
    assert list((tmp_path / "checkpoints").iterdir())


@pytest.mark.slow
def test_cli_run_writes_config_metrics_and_checkpoints(tmp_path):
    proc = cli("debug=smoke", f"hydra.run.dir={tmp_path}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "done: 400 frames" in proc.stdout
    assert (tmp_path / ".hydra" / "config.yaml").exists()
    log = (tmp_path / "train.log").read_text().splitlines()  # the run's own lines, as printed
    assert log[0] == (
        "budget: 400 frames (collector.total_frames); stops early at a greedy return >= 475.0 "
        "(eval.stop_return)"
    )
    assert log[-1] == proc.stdout.strip().splitlines()[-1] and log[-1].startswith("done: 400 frames")
    assert_finite_metrics(tmp_path)


@pytest.mark.slow
def test_cli_sweep_two_by_two_with_the_project_joblib_preset(tmp_path):
    proc = cli(
        "-m",
        "debug=smoke",
        "replay=per,impper",
        "seed=0,1",
        f"hydra.sweep.dir={tmp_path}",
        "hydra/launcher=impper_joblib",  # the joblib launcher, 2 processes
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = sorted(p for p in tmp_path.iterdir() if p.is_dir())
    assert [p.name for p in runs] == ["0_per_s0", "1_per_s1", "2_impper_s0", "3_impper_s1"]
    for run_dir in runs:
        assert_finite_metrics(run_dir)
    # two jobs print at once: each of a job's lines carries its number; its train.log does not
    lines = proc.stdout.splitlines()
    for num, run_dir in enumerate(runs):
        own = [line.removeprefix(f"[job {num}] ") for line in lines if line.startswith(f"[job {num}] ")]
        assert own == (run_dir / "train.log").read_text().splitlines()
    assert not [line for line in lines if line.startswith(("budget:", "done:"))]


@pytest.mark.slow
def test_short_pong_run(tmp_path):
    cfg = compose_config(
        "debug=smoke", "env=pong", "replay=impper", "replay.capacity=200", "eval.max_steps=100"
    )
    result = run(cfg, tmp_path)
    assert result["frames"] == 400
    assert_finite_metrics(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay.alpha=-1"], "replay.alpha (replay.sampler's alpha): alpha must be a finite number >= 0"),
        (["env.name=NoSuchEnv-v0"], "env.name='NoSuchEnv-v0' is not a registered gymnasium environment"),
        (["env=inverted_pendulum"], "algo=dqn needs a discrete action space"),
        (["algo=ddpg"], "algo=ddpg needs a continuous (bounded) action space"),
        (["hydra.run.dir=/proc/impper"], "output folder '/proc/impper' is not writable"),
        (["hydra.run.dir=/etc/hostname/run"], "output folder '/etc/hostname/run' is not writable"),
        (["resume=true"], "holds no run to continue (no .hydra/config.yaml)"),
    ],
)
def test_bad_input_gives_one_clear_line(args, message, tmp_path):
    run_dir = [] if any(a.startswith("hydra.run.dir") for a in args) else [f"hydra.run.dir={tmp_path}"]
    proc = cli("debug=smoke", *args, *run_dir)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert message in proc.stderr.strip().splitlines()[-1]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["replay.alpha=-1"], "replay.alpha (replay.sampler's alpha): alpha must be a finite number >= 0"),
        (["collector.total_frames=0"], "collector.total_frames=0 must be >= 1"),
        (["replay.batch_size=200"], "collector.init_random_frames=100 must be >= replay.batch_size=200"),
        (
            ["replay.batch_size=400", "collector.init_random_frames=500"],
            "replay.batch_size=400 must be <= replay.capacity=300 (a batch is drawn from the items the "
            "memory holds): lower the batch or raise the capacity",
        ),
        (["replay=base"], "replay=base is the fields the replay schemes share, not a scheme"),
        (["env.name=NoSuchEnv-v0"], "is not a registered gymnasium environment"),  # found while building
    ],
    ids=["alpha", "total_frames", "batch-above-random-frames", "batch-above-capacity", "replay-base", "env"],
)
def test_a_refused_run_leaves_no_run_folder(args, message, tmp_path):
    """In the default run folder (outputs/<date>/<time>_...) nothing stays; in a folder the command
    line names, nothing is written (a validation error comes before Hydra makes it)."""
    proc = cli("debug=smoke", *args, cwd=tmp_path)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr, proc.stderr
    assert not any(tmp_path.iterdir())
    if args[0] != "env.name=NoSuchEnv-v0":
        proc = cli("debug=smoke", *args, f"hydra.run.dir={tmp_path / 'named'}")
        assert message in proc.stderr and not (tmp_path / "named").exists()


@pytest.mark.slow
def test_type_error_is_hydras_message(tmp_path):
    proc = cli("seed=abc", f"hydra.run.dir={tmp_path}")
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert "seed" in proc.stderr and "abc" in proc.stderr


def test_a_bad_loss_node_value_names_the_node(tmp_path):
    """Checked when the loss is built (it needs the environment), before any training."""
    with pytest.raises(ValueError, match=r"^replay.loss: tau_min must be >= 0, got tau_min=-1"):
        run(compose_config("debug=smoke", "replay.loss.tau_min=-1"), tmp_path)


# An OSError while training (a full disk, say), raised from the first gradient step at or after
# the given frame; before the fix the CLI turned it into one line without the frame or a traceback.
FAIL_AFTER = """
from torchrl_impper.trainers.run import Run
train_step = Run.train_step

def failing_train_step(self):
    if self.counters.frames >= {frames}:
        raise OSError(28, "No space left on device")
    return train_step(self)
"""


@pytest.mark.parametrize(("frames", "checkpoint"), [(300, "checkpoint-000000000200"), (150, None)])
def test_an_error_while_training_keeps_its_traceback(frames, checkpoint, tmp_path, monkeypatch):
    namespace = {}
    exec(FAIL_AFTER.format(frames=frames), namespace)
    monkeypatch.setattr(Run, "train_step", namespace["failing_train_step"])
    with pytest.raises(Exception, match=f"^training failed at {frames} frames") as raised:
        run(compose_config("debug=smoke"), tmp_path)
    message = str(raised.value)
    assert "OSError: [Errno 28] No space left on device" in message
    if checkpoint:
        assert (
            f"the last good state is checkpoint {tmp_path / 'checkpoints' / checkpoint} (continue with"
            in message
        )
    else:
        assert "no checkpoint holds a good state of this run" in message
    assert isinstance(raised.value.__cause__, OSError)
    log = (tmp_path / "train.log").read_text()
    assert log.startswith("budget: 400 frames (collector.total_frames)")  # the run's messages first
    assert f"\ntraining failed at {frames} frames" in log
    assert "Traceback (most recent call last)" in log and "in failing_train_step" in log


@pytest.mark.slow
def test_the_cli_prints_the_traceback_of_an_error_while_training(tmp_path):
    code = FAIL_AFTER.format(frames=300) + (
        "Run.train_step = failing_train_step\nfrom torchrl_impper.train import main\nmain()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "debug=smoke", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode != 0
    assert "Traceback (most recent call last)" in proc.stderr and "in failing_train_step" in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("impper-train: error: training failed at 300 frames"), last
    assert "checkpoint-000000000200" in last and str(tmp_path / "train.log") in last
    assert "No space left on device" in (tmp_path / "train.log").read_text()


MUJOCO_TASKS = ("inverted_pendulum", "inverted_double_pendulum", "reacher", "hopper", "walker2d", "humanoid")


@pytest.mark.slow
@pytest.mark.parametrize("env", MUJOCO_TASKS)
@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_td3_and_sac_train_on_every_mujoco_task(algo, env, tmp_path):
    cfg = compose_config(
        "debug=smoke",
        f"algo={algo}",
        f"env={env}",
        "replay=impper",
        "collector.total_frames=200",
        "eval.max_steps=50",
    )
    assert run(cfg, tmp_path)["frames"] == 200
    metrics = assert_finite_metrics(tmp_path)
    assert metrics["train/loss_qvalue"] and metrics["train/w_mean"]
