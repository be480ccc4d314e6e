"""A run killed with SIGTERM or SIGKILL and resumed with the README's command (only the run folder
and ``resume=true``) ends exactly where the uninterrupted run ends, under its own config and with
every metric logged once; an override that would change the run is refused; a damaged newest
checkpoint is skipped for the one before; a save killed halfway is never a checkpoint."""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from torchrl.checkpoint import Checkpoint, CheckpointRotation

from tests.integration.helpers import MEASURED, cli, compose_config, scalars
from tests.integration.test_run_folder import STOP_AT
from torchrl_impper._torchrl_compat import multistep_frames, sum_tree
from torchrl_impper.trainers import progress as progress_module
from torchrl_impper.trainers.checksums import write_checksums
from torchrl_impper.trainers.run import Run

ARGS = ["debug=smoke", "collector.total_frames=1200", "checkpoint.every_frames=0", "logger.every_frames=50"]


def start(run_dir: Path, *extra: str, args: list[str] = ARGS) -> subprocess.Popen:
    command = [sys.executable, "-m", "torchrl_impper.train", *args, f"hydra.run.dir={run_dir}", *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def resume_as_the_readme_says(run_dir: Path) -> str:
    """``impper-train hydra.run.dir=<run folder> resume=true``; returns its stdout."""
    proc = cli(f"hydra.run.dir={run_dir}", "resume=true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def saved_config_files(run_dir: Path) -> dict[str, bytes]:
    return {name: (run_dir / name).read_bytes() for name in SAVED_FILES}


SAVED_FILES = (".hydra/config.yaml", ".hydra/overrides.yaml", ".hydra/hydra.yaml", "config_resolved.yaml")


def final_replay(run_dir: Path):
    """The replay buffer of the run's newest checkpoint, rebuilt from the run's config."""
    trainer = Run(compose_config(*ARGS), run_dir / "reload")
    Checkpoint(replay=trainer.replay).load(
        CheckpointRotation(run_dir / "checkpoints", keep_last=2).latest(), components=["replay"]
    )
    return trainer.replay


def deterministic(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if not k.startswith(MEASURED)}


@pytest.mark.slow
def test_kill_and_resume_equals_the_uninterrupted_run(tmp_path):
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    reference = start(straight)
    victim = start(interrupted)
    eval_file = interrupted / "logs" / "metrics" / "scalars" / "eval" / "return.csv"
    deadline = time.time() + 120
    while not eval_file.exists() and victim.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    victim.send_signal(signal.SIGTERM)
    out, err = victim.communicate(timeout=120)
    assert victim.returncode == 128 + signal.SIGTERM, err[-2000:]  # the signal's exit code
    assert "stopped by signal 15" in out
    killed_at = int(out.split("checkpoint-")[1].split()[0].rstrip(";"))
    assert killed_at < 1200

    saved = saved_config_files(interrupted)
    out = resume_as_the_readme_says(interrupted)
    assert f"resume: continuing from {interrupted / 'checkpoints'}" in out
    assert f"checkpoint-{killed_at:012d} ({killed_at} frames)" in out
    assert saved_config_files(interrupted) == saved  # never overwritten
    _, err = reference.communicate(timeout=240)
    assert reference.returncode == 0, err[-2000:]

    assert deterministic(scalars(interrupted)) == deterministic(scalars(straight))
    a, b = final_replay(straight), final_replay(interrupted)
    assert len(a) == len(b) == 300
    assert (a.storage[:] == b.storage[:]).all()
    assert a.writer.clock == b.writer.clock == 1200
    state_a, state_b = a.sampler.state_dict()["impper"], b.sampler.state_dict()["impper"]
    for key in ("inserted", "last_write"):
        np.testing.assert_array_equal(state_a["timestamps"][key], state_b["timestamps"][key])
    np.testing.assert_array_equal(state_a["model"]["rows"], state_b["model"]["rows"])
    assert state_a["predicted_sum"] == state_b["predicted_sum"]
    assert state_a["min_q"] == state_b["min_q"]
    np.testing.assert_array_equal(a.sampler.stored_priorities(), b.sampler.stored_priorities())


# The victim of SIGKILL: the real CLI, which kills itself once it has logged 500 frames' metrics,
# past its checkpoint at 400 and before the one at 600 (a kill at a frame known in advance).
KILL_AT = """
import os, signal
from torchrl_impper.trainers.run import Run
iteration = Run.iteration

def iteration_then_kill(self, data):
    logs = iteration(self, data)
    if self.counters.frames >= {frames}:
        os.kill(os.getpid(), signal.SIGKILL)
    return logs

Run.iteration = iteration_then_kill
from torchrl_impper.train import main
main()
"""
KILLED = [*ARGS[:2], "checkpoint.every_frames=200", "logger.every_frames=50"]


def assert_each_metric_logged_once(run_dir: Path, reference: Path) -> None:
    """Every CSV strictly increasing in frames and, row for row, the uninterrupted run's (timings
    and RSS: the same frames)."""
    metrics, expected = scalars(run_dir), scalars(reference)
    assert sorted(metrics) == sorted(expected)
    for name, rows in metrics.items():
        frames = [frame for frame, _ in rows]
        assert all(a < b for a, b in zip(frames, frames[1:], strict=False)), name
        measured = name.startswith(MEASURED)
        assert (frames if measured else rows) == (
            [frame for frame, _ in expected[name]] if measured else expected[name]
        ), name


@pytest.mark.slow
def test_sigkill_between_checkpoints_then_the_readme_resume_logs_each_frame_once(tmp_path):
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    reference = start(straight, args=KILLED)
    victim = subprocess.run(
        [sys.executable, "-c", KILL_AT.format(frames=530), *KILLED, f"hydra.run.dir={killed}"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert victim.returncode == -signal.SIGKILL, victim.stderr[-2000:]
    left = scalars(killed)
    assert 500 <= max(frame for rows in left.values() for frame, _ in rows) <= 530  # past the checkpoint
    assert CheckpointRotation(killed / "checkpoints", keep_last=2).latest().name.endswith("400")
    saved = saved_config_files(killed)

    refused = cli(f"hydra.run.dir={killed}", "resume=true", "seed=1")
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    assert refused.stderr.strip().splitlines()[-1] == (
        "impper-train: error: resume=true continues the run under its own config, but seed=1 changes seed "
        "from 0 (this run) to 1; drop that override, or start a new run in another folder"
    )
    assert scalars(killed) == left and saved_config_files(killed) == saved

    out = resume_as_the_readme_says(killed)
    assert f"resume: continuing from {killed / 'checkpoints' / 'checkpoint-000000000400'} (400 frames)" in out
    assert "resume: cut " in out and "metric files back to frame 400" in out
    assert "done: 1200 frames" in out
    assert saved_config_files(killed) == saved
    out, err = reference.communicate(timeout=240)
    assert reference.returncode == 0, err[-2000:]
    assert "estimate: " in out and "for the remaining " in out  # after 50 learning batches
    assert_each_metric_logged_once(killed, straight)


@pytest.mark.slow
def test_resume_accepts_the_runs_own_overrides_again_and_reporting_changes(tmp_path):
    """The repeated-overrides form (what scripts that resume by re-running their command give),
    with a logging cadence and a progress setting that change nothing the run computes."""
    run_dir = tmp_path / "run"
    proc = subprocess.run(  # stopped at 200 frames as SIGTERM stops it (a finished run does not resume)
        [sys.executable, "-c", STOP_AT, *SHORT, f"hydra.run.dir={run_dir}"], capture_output=True, timeout=240
    )
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr[-2000:]
    saved = saved_config_files(run_dir)
    proc = cli(*SHORT, f"hydra.run.dir={run_dir}", "resume=true", "logger.every_frames=100", "progress=false")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "with logger.every_frames=100" in proc.stdout
    latest = run_dir / "checkpoints" / "checkpoint-000000000200"
    assert f"resume: continuing from {latest} (200 frames)" in proc.stdout
    assert saved_config_files(run_dir) == saved


@pytest.mark.slow
def test_resume_needs_a_run_and_the_folder_stays_as_it_was(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = cli(f"hydra.run.dir={empty}", "resume=true")
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        f"impper-train: error: resume=true but {empty} holds no run to continue (no .hydra/config.yaml); "
        "drop resume=true to start a new run there"
    )
    assert not any(empty.iterdir())
    proc = cli(f"hydra.run.dir={empty}", "resume=true", "hydra.job.chdir=true")
    assert proc.stderr.strip().splitlines()[-1] == (
        "impper-train: error: resume=true takes the run folder (hydra.run.dir) and no other Hydra "
        "setting, got hydra.job.chdir=true: the run keeps the Hydra settings it was started with"
    )
    proc = cli(f"hydra.run.dir={tmp_path / 'missing'}", "resume=true")
    assert proc.returncode != 0 and not (tmp_path / "missing").exists()
    proc = cli("-m", "resume=true", "seed=0,1")
    assert proc.returncode != 0 and "resume=true continues one run" in proc.stderr


# --------------------------------------------------------------------- damaged checkpoints
# 600 frames, checkpoints every 200, the two newest kept
SHORT = [
    "debug=smoke",
    "collector.total_frames=600",
    "checkpoint.every_frames=200",
    "checkpoint.keep_last=2",
    "logger.every_frames=50",
]


def train_in_process(run_dir: Path, *extra: str, stop_at: int | None = None) -> Run:
    """Trains in this process; ``stop_at``: stop there as SIGTERM would (checkpoint and return)."""
    trainer = Run(compose_config(*SHORT, *extra), run_dir)
    if stop_at is not None:
        trainer.on_batch.append(lambda t, logs: t.request_stop() if t.counters.frames == stop_at else None)
    try:
        trainer.train()
    finally:
        trainer.close()
    return trainer


def logged_rows(run_dir: Path) -> dict[str, list]:
    """Every logged (frame, value) per metric, in order (a resumed run cuts what came after the
    checkpoint it continued from before logging it again)."""
    return deterministic(scalars(run_dir))


@pytest.fixture(scope="module")
def straight_600(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("straight")
    train_in_process(run_dir)
    return run_dir


def damage(path: Path, how: str) -> None:
    """Truncates to half, or overwrites, the file ``path`` or every file below the folder ``path``."""
    for file in [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()):
        data = file.read_bytes()
        file.write_bytes(data[: len(data) // 2] if how == "truncate" else b"\x00 not what was saved")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("part", "how"),
    [("schedule", "truncate"), ("replay", "overwrite"), ("manifest.json", "overwrite")],
    ids=["truncated-schedule", "overwritten-replay", "overwritten-manifest"],
)
def test_resume_skips_a_damaged_latest_checkpoint(part, how, straight_600, tmp_path, capsys):
    """The newest checkpoint does not load: resume says so and why, continues from the one before,
    and ends exactly where the undamaged run ends (nothing of the damaged one stays loaded: the
    schedule loads after the counters, the RNG and the replay buffer)."""
    train_in_process(tmp_path, stop_at=400)
    older, latest = CheckpointRotation(tmp_path / "checkpoints", keep_last=2).checkpoints()
    assert latest.name.endswith("400") and older.name.endswith("200")
    damage(next(latest.glob(f"components/*-{part}")) if part != "manifest.json" else latest / part, how)
    write_checksums(latest)  # taken of the damage, so the load itself fails (test_checkpoint_manifest.py)
    capsys.readouterr()

    resumed = train_in_process(tmp_path, "resume=true")
    out = capsys.readouterr().out
    assert f"resume: skipped {latest} (" in out
    if part == "manifest.json":
        assert "no readable checkpoint manifest" in out
    elif part == "replay":  # its torch file is no longer one: refused before anything loads
        assert f"{part}/sampler/impper_sampler.pt holds more than data (not a torch.save zip file" in out
    else:
        assert "CheckpointError" in out and part in out  # the reason names the component
    assert f"resume: continuing from {older} (200 frames)" in out
    assert resumed.counters.frames == 600
    assert logged_rows(tmp_path) == logged_rows(straight_600)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:last_cursor is None")  # saving a buffer just loaded, before a write
def test_a_save_killed_halfway_never_becomes_the_latest(tmp_path, capsys, monkeypatch):
    train_in_process(tmp_path, stop_at=400)
    trainer = Run(compose_config(*SHORT), tmp_path)  # a live run at 400 frames
    rotation = trainer.checkpoints.rotation
    saved = rotation.checkpoints()
    trainer.resume()

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # stops the save between two component files, as a kill would

    # interrupted while writing the components: nothing is published, the newest stays the newest
    monkeypatch.setattr(trainer.schedule, "state_dict", killed)
    try:
        with pytest.raises(KeyboardInterrupt):
            rotation.save(trainer.checkpoint, step=600)
    finally:
        trainer.close()
    monkeypatch.undo()
    assert rotation.checkpoints() == saved and rotation.latest() == saved[-1]
    # what SIGKILL leaves behind: TorchRL's staging folder, half written, no manifest yet
    stage = rotation.directory / f".{saved[-1].name[:-3]}600.stage-0123abcd"
    shutil.copytree(saved[-1], stage)
    (stage / "manifest.json").unlink()
    damage(next(stage.glob("components/*-replay")), "truncate")
    assert rotation.latest() == saved[-1]
    capsys.readouterr()

    resumed = train_in_process(tmp_path, "resume=true")
    out = capsys.readouterr().out
    assert f"resume: removing {stage.name}, a save that never finished" in out
    assert "skipped" not in out and not stage.exists()
    assert resumed.counters.frames == 600


@pytest.mark.slow
def test_sub_sampled_sweeps_resume_exactly(tmp_path):
    """With sweep_fraction < 1 the subsets come from the schedule's generator: a run stopped at 400
    frames and resumed draws the subsets, and logs the sweeps' estimates, of the straight run."""
    sub = ("replay.schedule.sweep_fraction=0.3", "replay.refit_every=15")
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train_in_process(straight, *sub)
    train_in_process(interrupted, *sub, stop_at=400)
    resumed = train_in_process(interrupted, *sub, "resume=true")
    assert resumed.counters.frames == 600
    rows = logged_rows(straight)
    assert rows["sweep/estimated_sum"] and "sweep/exact_sum" not in rows
    assert logged_rows(interrupted) == rows


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["per", "impper"])
def test_a_checkpoint_on_the_cpp_trees_resumes_on_the_tensor_tree(tmp_path, scheme):
    """A compiled run checkpointed on TorchRL's C++ trees (replay.tree=torchrl, what such runs
    used before replay.tree existed) resumes with replay.tree=auto on the tensor tree: every
    stored priority and the running maximum carried over, and the run finishes its budget."""
    run = tmp_path / "run"
    common = ("compile.compile=true", f"replay={scheme}")
    stopped = train_in_process(run, *common, "replay.tree=torchrl", stop_at=400)
    cpp = stopped.replay.sampler
    size = len(stopped.replay)
    stored = np.array([sum_tree(cpp)[i] for i in range(size)])
    resumed = Run(compose_config(*SHORT, *common, "resume=true"), run)
    try:
        resumed.resume()
        tree = resumed.replay.sampler
        assert type(resumed.update).__name__ == "FusedReplayStep" and resumed.counters.frames == 400
        np.testing.assert_array_equal(tree.tree.leaves[:size].numpy(), stored)
        assert (tree.tree.leaves[size:] == 0).all()
        assert tree.default_priority == pytest.approx(float(cpp._max_priority[0]), rel=1e-6)
        resumed.train()
        assert resumed.counters.frames == 600
    finally:
        resumed.close()


@pytest.mark.slow
@pytest.mark.parametrize(("tree", "step"), [("auto", "FusedReplayStep"), ("torchrl", "FusedStep")])
def test_a_compiled_run_resumes_exactly(tmp_path, monkeypatch, tree, step):
    """compile.compile=true (issue #32): a run stopped at 400 frames and resumed in a fresh trainer,
    which compiles its step again, logs every metric of the straight compiled run, value for value:
    with Imp-PER's tensor tree drawn and written inside the step (replay.tree=auto, issue #45) and
    with TorchRL's C++ trees outside it."""
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    monkeypatch.setattr(progress_module, "ESTIMATE_AFTER", (10, 30.0))  # an estimate within this short run
    options = ("compile.compile=true", f"replay.tree={tree}")
    train_in_process(straight, *options)
    train_in_process(interrupted, *options, stop_at=400)
    resumed = train_in_process(interrupted, *options, "resume=true")
    assert type(resumed.update).__name__ == step
    assert resumed.update.compiled and resumed.counters.frames == 600
    assert logged_rows(interrupted) == logged_rows(straight)
    # the compile's cost is said, and kept out of the rate: the diagnostics graph compiles (seconds)
    # within the estimate's 10 batches of 100 frames, so with it the rate would be far below 30/s
    said = (straight / "train.log").read_text()
    assert said.count("compiled the learner's step in") == 1  # one graph, diagnostics in it
    rate = float(re.search(r"estimate: ([\d,.]+) frames/s", said).group(1).replace(",", ""))
    assert rate > 30, said


@pytest.mark.slow
@pytest.mark.parametrize("replay", ["per_rank", "impper_rank"])
def test_rank_based_runs_resume_exactly(replay, tmp_path):
    """Rank-based PER (issue #36): a run stopped at 400 frames and resumed from its checkpoint
    (the ranks, the last sort, the sketch and the generator in the sampler's dump) logs every
    metric of the straight run, value for value, its re-sorts and sweeps included."""
    args = (f"replay={replay}", "replay.refit_every=15")
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train_in_process(straight, *args)
    train_in_process(interrupted, *args, stop_at=400)
    resumed = train_in_process(interrupted, *args, "resume=true")
    assert resumed.counters.frames == 600
    assert type(resumed.replay.sampler).__name__ == {"per_rank": "RankBasedSampler"}.get(
        replay, "RankImpPERSampler"
    )
    assert logged_rows(interrupted) == logged_rows(straight)


@pytest.mark.slow
def test_n_step_runs_resume_exactly(tmp_path):
    """n-step returns: the frames TorchRL's ``MultiStepTransform`` holds back for their future go
    through the checkpoint on disk, which stores a TensorDict inside a ``state_dict`` as its nested
    dict of tensors. A run stopped at 400 frames and resumed writes the same transitions and logs
    every metric of the straight run, value for value."""
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train_in_process(straight, "replay.n_steps=3")
    train_in_process(interrupted, "replay.n_steps=3", stop_at=400)
    resumed = train_in_process(interrupted, "replay.n_steps=3", "resume=true")
    assert resumed.counters.frames == 600
    assert logged_rows(interrupted) == logged_rows(straight)


@pytest.mark.slow
@pytest.mark.parametrize(
    "env",
    [
        ("env=hopper", "algo=td3"),
        ("env=blind_cliffwalk",),
        ("env=pong", "replay.capacity=200", "eval.max_steps=100"),
    ],
    ids=["mujoco", "cliffwalk", "atari"],
)
def test_each_env_kind_resumes_mid_episode_exactly(env, tmp_path, capsys):
    """The training env mid-episode is saved as data, not pickled (issue #50, envs/state.py): MuJoCo's
    integration state, the Cliffwalk's state, ALE's emulator state and CatFrames' last frames, each
    with the generators that draw the next episode. A run stopped at 400 frames and resumed goes on
    with its episode (no restart line) and logs every metric of the straight run, value for value.
    CartPole (above) and MinAtar (test_frame_memory.py) are resumed the same way."""
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train_in_process(straight, *env)
    train_in_process(interrupted, *env, stop_at=400)
    capsys.readouterr()
    resumed = train_in_process(interrupted, *env, "resume=true")
    assert "its episode restarts" not in capsys.readouterr().out
    assert resumed.counters.frames == 600
    assert logged_rows(interrupted) == logged_rows(straight)


def test_n_step_frames_are_dropped_where_the_episodes_restart(tmp_path, capsys):
    """Two envs (gymnasium's vector env does not pickle): the resumed run starts new episodes, so
    the frames held back for their n-step future cannot be joined to the next batch (their windows
    would run across the restart without a done flag). The resume drops them, says so, and the
    first items it writes are the new batch's own, each window inside its env's new episode."""
    args = ("replay.n_steps=3", "collector.num_envs=2")
    train_in_process(tmp_path, *args, stop_at=400)
    capsys.readouterr()
    trainer = Run(compose_config(*SHORT, *args, "resume=true"), tmp_path)
    try:
        trainer.resume()
        (transform,) = trainer.replay.transform
        assert multistep_frames(transform) is None  # nothing held back from before the restart
        out = capsys.readouterr().out
        assert "its episode restarts; the frames held back for their 3-step future are dropped" in out
        batch = next(iter(trainer.parts.collection.batches()))
        written = trainer.replay.extend(batch.clone()).reshape(-1)
        # every item written is one of the new batch's frames whose 3-step future is in it
        expected = batch["observation"][:, :-3].reshape(-1, batch["observation"].shape[-1])
        stored = trainer.replay.storage[written]["observation"]
        assert len(written) == len(expected)
        assert (stored[:, None, :] == expected[None]).all(-1).any(1).all()
    finally:
        trainer.close()
