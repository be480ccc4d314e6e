"""The run's hooks (``trainers/run.py:Run``, issue #47): each is called where the class's table
says, with what it says (checked against what the run wrote: its metric CSVs and its result), a
hook's ``request_stop`` stops the run as SIGTERM does, and an error a hook raises is a training
error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.integration.helpers import compose_config, scalars
from torchrl_impper.trainers.run import Run, TrainingError

# debug=smoke: 400 frames in batches of 10, learning from frame 100, evaluations every 200
# frames, metrics every 100, checkpoints every 200
SMOKE = ["debug=smoke"]


def recorded(run_dir: Path, *overrides: str) -> tuple[Run, dict[str, list]]:
    """A run of ``debug=smoke`` whose four hooks record each call: (frame, argument)."""
    run = Run(compose_config(*SMOKE, *overrides), run_dir)
    calls: dict[str, list] = {"batch": [], "log": [], "eval": [], "stop": []}
    run.on_batch.append(lambda r, logs: calls["batch"].append((r.counters.frames, dict(logs))))
    run.on_log.append(lambda r, metrics: calls["log"].append((r.counters.frames, dict(metrics))))
    run.on_eval.append(lambda r, mean: calls["eval"].append((r.counters.frames, mean)))
    run.on_stop.append(lambda r, result: calls["stop"].append((r.counters.frames, result)))
    return run, calls


def train(run: Run) -> dict:
    try:
        return run.train()
    finally:
        run.close()


def test_each_hook_sees_what_the_run_wrote(tmp_path):
    run, calls = recorded(tmp_path)
    result = train(run)
    assert result["status"] == "done"
    assert calls["stop"] == [(400, result)]
    assert [frame for frame, _ in calls["batch"]] == list(range(10, 401, 10))
    logged = scalars(tmp_path)
    assert calls["eval"] == [(frame, pytest.approx(value)) for frame, value in logged["eval/return"]]
    assert [frame for frame, _ in calls["eval"]] == [200, 400]
    assert result["eval_return"] == pytest.approx(calls["eval"][-1][1])
    # on_log, metric by metric, is what the CSVs hold: the same frames, the same values
    seen: dict[str, list] = {}
    for frame, metrics in calls["log"]:
        for name, value in metrics.items():
            seen.setdefault(name, []).append((frame, value))
    assert sorted(seen) == sorted(logged)
    for name, rows in logged.items():
        expected = [(frame, pytest.approx(value, rel=1e-5, abs=1e-8)) for frame, value in rows]
        assert seen[name] == expected, name
    # a batch's logs hold what was written at its frame
    by_frame = {frame: metrics for frame, metrics in calls["log"]}
    for frame, logs in calls["batch"]:
        finite = {k: v for k, v in logs.items() if v is not None and math.isfinite(v)}
        assert finite == by_frame.get(frame, {}), frame


def test_a_hook_stops_the_run_as_sigterm_does(tmp_path):
    run, calls = recorded(tmp_path)
    run.on_eval.append(lambda r, mean: r.request_stop())  # after the first evaluation
    result = train(run)
    assert result["status"] == "stopped" and result["frames"] == 200
    assert calls["stop"] == [(200, result)]
    assert [frame for frame, _ in calls["eval"]] == [200]
    assert run.last_good_checkpoint is not None and run.last_good_checkpoint.exists()
    assert not (tmp_path / "finished.json").exists()  # a stopped run is not finished: it resumes


def test_an_error_in_a_hook_is_a_training_error(tmp_path):
    run, calls = recorded(tmp_path)

    def fails_at_300(r: Run, metrics: dict) -> None:
        if r.counters.frames == 300:
            raise RuntimeError("the hook's own failure")

    run.on_log.append(fails_at_300)
    with pytest.raises(TrainingError, match=r"at 300 frames .*RuntimeError: the hook's own failure"):
        train(run)
    assert calls["stop"] == []
    assert "the hook's own failure" in (tmp_path / "train.log").read_text()
