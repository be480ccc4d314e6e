"""One run per folder, and an honest end line (issue #33, items 2, 6, 7 and the resume half of 10).

* A new run into a folder that holds a run is refused, in one line that says how to resume or where
  to start, and nothing in the folder changes (every file's bytes and mtime, every folder's entries).
* Resuming a finished run says it is finished, prints its result and changes nothing.
* The budget's end is evaluated; ``done`` is said only when the budget is done, a signal's stop
  says where it stopped and how to resume; a resumed run's last greedy return comes from its logs.
* A resume with another ``algo`` names ``algo``, not the keys the group sets.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.helpers import cli, compose_config, scalars
from torchrl_impper.train import run
from torchrl_impper.trainers.run import Run

# 300 frames, evaluated every 200: the end of the budget (300) is not an evaluation's cadence
FINISHED = ["debug=smoke", "collector.total_frames=300"]


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every file's SHA-256, size and mtime, and every folder's entries and mtime."""
    out = {}
    for path in sorted([folder, *folder.rglob("*")]):
        name = path.relative_to(folder).as_posix()
        stat = path.stat()
        if path.is_dir():
            out[name + "/"] = (sorted(p.name for p in path.iterdir()), stat.st_mtime_ns)
        else:
            out[name] = (hashlib.sha256(path.read_bytes()).hexdigest(), stat.st_size, stat.st_mtime_ns)
    return out


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, str]:
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    proc = cli(*FINISHED, f"hydra.run.dir={run_dir}", "progress=true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    BARS[run_dir] = [line for line in proc.stderr.splitlines() if "frames" in line and "eval_return" in line]
    return run_dir, proc.stdout


BARS: dict[Path, list[str]] = {}  # the finished run's progress-bar lines (its stderr)


@pytest.mark.slow
def test_the_end_of_the_budget_is_evaluated_and_the_end_line_says_done(finished):
    run_dir, out = finished
    evaluations = scalars(run_dir)["eval/return"]
    assert [frame for frame, _ in evaluations] == [200, 300]  # the cadence's, then the budget's end
    assert [frame for frame, _ in scalars(run_dir)["time/train_seconds"]] == [200, 300]
    last = f"done: 300 frames, greedy return {evaluations[-1][1]:.1f}; run folder {run_dir}"
    assert out.strip().splitlines()[-1] == last
    # the bar's last line shows that same return (the budget's end is evaluated after the loop)
    assert f"eval_return={evaluations[-1][1]:.3g}" in BARS[run_dir][-1].replace(" ", ""), BARS[run_dir]
    assert (run_dir / "train.log").read_text().splitlines()[-1] == last
    marker = json.loads((run_dir / "finished.json").read_text())
    assert marker == {
        "status": "done",
        "frames": 300,
        "eval_return": evaluations[-1][1],
        "checkpoint": "checkpoint-000000000300",
    }


@pytest.mark.slow
def test_a_new_run_into_a_finished_runs_folder_is_refused_and_changes_nothing(finished, tmp_path):
    run_dir, _ = finished
    before = snapshot(run_dir)
    line = one_line_error(cli(*FINISHED, f"hydra.run.dir={run_dir}"))
    assert line.startswith(f"impper-train: error: {run_dir} holds a finished run (done: 300 frames, greedy")
    assert line.endswith("one folder holds one run: start a new run in another folder")
    assert snapshot(run_dir) == before
    with pytest.raises(ValueError, match="holds a finished run"):  # the Python API refuses it too
        run(compose_config(*FINISHED), run_dir)
    assert snapshot(run_dir) == before


@pytest.mark.slow
def test_resuming_a_finished_run_prints_its_result_and_changes_nothing(finished):
    run_dir, out = finished
    before = snapshot(run_dir)
    proc = cli(f"hydra.run.dir={run_dir}", "resume=true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = out.strip().splitlines()[-1].split("; run folder ")[0]
    assert proc.stdout.strip() == (
        f"resume: {run_dir} is finished ({result}); nothing to continue, nothing changed: start a new run "
        "in another folder"
    )
    assert "last_cursor is None" not in proc.stderr
    assert snapshot(run_dir) == before
    trainer = Run(compose_config(*FINISHED, "resume=true"), run_dir)  # in Python too
    try:
        ended = trainer.train()
    finally:
        trainer.close()
    assert ended["status"] == "done" and ended["frames"] == 300 and ended["finished_before"]
    assert snapshot(run_dir) == before


@pytest.mark.slow
def test_a_resume_with_another_algo_names_the_group(finished):
    run_dir, _ = finished
    before = snapshot(run_dir)
    line = one_line_error(cli(f"hydra.run.dir={run_dir}", "resume=true", "algo=ddpg"))
    assert line.startswith(
        "impper-train: error: resume=true continues the run under its own config, but algo=ddpg changes "
        "algo from 'dqn' (this run) to 'ddpg'; drop that override"
    )
    assert "algo.actor_lr" not in line and line.endswith("start a new run in another folder")
    assert snapshot(run_dir) == before


# A run stopped at 200 frames as SIGTERM stops it (the handler's flag, set at a known frame)
STOP_AT = """
import signal
from torchrl_impper.trainers.run import Run
iteration = Run.iteration

def iteration_then_stop(self, data):
    logs = iteration(self, data)
    if self.counters.frames == 200:
        self.request_stop(signal.SIGTERM)
    return logs

Run.iteration = iteration_then_stop
from torchrl_impper.train import main
main()
"""


@pytest.mark.slow
def test_a_stop_says_where_and_how_to_resume_and_its_folder_is_kept_for_the_resume(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-c", STOP_AT, "debug=smoke", f"hydra.run.dir={run_dir}"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr[-2000:]  # the signal's exit code
    last = proc.stdout.strip().splitlines()[-1]
    checkpoint = run_dir / "checkpoints" / "checkpoint-000000000200"
    assert last == (
        f"stopped by signal 15 at 200 frames: checkpoint {checkpoint}; "
        f"resume with impper-train hydra.run.dir={run_dir} resume=true"
    )
    assert "done" not in proc.stdout and not (run_dir / "finished.json").exists()

    before = snapshot(run_dir)
    line = one_line_error(cli("debug=smoke", f"hydra.run.dir={run_dir}"))
    assert line == (
        f"impper-train: error: {run_dir} holds a run already (checkpoints/, logs/, .hydra/, "
        "config_resolved.yaml, train.log), and one folder holds one run: continue it with impper-train "
        f"hydra.run.dir={run_dir} resume=true, or start a new run in another folder"
    )
    assert snapshot(run_dir) == before
    if importlib.util.find_spec("tensorboard") is None:  # a resume refused for the machine: no line either
        line = one_line_error(cli(f"hydra.run.dir={run_dir}", "resume=true", "logger.backend=tensorboard"))
        assert line == (
            "impper-train: error: resume=true: logger.backend=tensorboard needs the tensorboard package, "
            "which is not installed: pip install tensorboard (or logger.backend=csv)"
        )
        assert snapshot(run_dir) == before

    # the resumed run's greedy return is the one its logs hold, not nan, until it evaluates again
    trainer = Run(compose_config("debug=smoke", "resume=true"), run_dir)
    try:
        trainer.resume()
        assert trainer.last_eval_return == scalars(run_dir)["eval/return"][-1][1]
        assert not math.isnan(trainer.last_eval_return)
    finally:
        trainer.close()


@pytest.mark.slow
def test_a_folder_that_holds_no_run_takes_a_new_run(tmp_path):
    """A folder holding no run (an empty one, or other files) takes a new run."""
    (tmp_path / "notes.txt").write_text("mine")
    proc = cli("debug=smoke", "collector.total_frames=200", f"hydra.run.dir={tmp_path}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "finished.json").exists()


@pytest.mark.slow
def test_a_run_of_0_2_does_not_load(finished, tmp_path):
    """0.2.0 wrote no finished.json and no checksums: its checkpoints do not load (the CHANGELOG
    says so), and its resume is one line that changes nothing but the log's lines."""
    run_dir = tmp_path / "run"
    shutil.copytree(finished[0], run_dir)
    (run_dir / "finished.json").unlink()
    for listing in run_dir.glob("checkpoints/*/checksums.json"):
        listing.unlink()
    before = snapshot(run_dir)
    line = one_line_error(cli(f"hydra.run.dir={run_dir}", "resume=true"))
    assert "no checkpoint in" in line and "torchrl-impper 0.2.0 or earlier (those do not load)" in line
    after = snapshot(run_dir)  # the run's own files as they were (the folder's mtime: a write probe)
    assert after["./"][0] == before["./"][0]
    assert {k: v for k, v in after.items() if k not in ("./", "train.log")} == {
        k: v for k, v in before.items() if k not in ("./", "train.log")
    }


@pytest.mark.slow
def test_a_run_stopped_between_its_last_save_and_its_end_is_ended_by_its_resume(finished, tmp_path):
    """Its checkpoint is at the budget but its marker was never written: resume writes what was
    left (the evaluation its logs lack, a checkpoint, the marker) and says done."""
    run_dir = tmp_path / "run"
    shutil.copytree(finished[0], run_dir)
    (run_dir / "finished.json").unlink()
    expected = scalars(run_dir)
    trainer = Run(compose_config(*FINISHED, "resume=true"), run_dir)
    try:
        result = trainer.train()
    finally:
        trainer.close()
    assert result == {"status": "done", "frames": 300, "eval_return": expected["eval/return"][-1][1]}
    assert scalars(run_dir)["eval/return"] == expected["eval/return"]  # evaluated once at 300
    assert json.loads((run_dir / "finished.json").read_text())["status"] == "done"
