"""Checked before anything starts (issue #33, items 8, 9, 10): every job of a ``-m`` sweep is
composed and validated before the first one runs, and a bad one is named by its job number; a
budget at or below the warm-up, ``device=cuda`` without a GPU and a logger whose package is
missing are refused in one line that names the fix. Nothing is left behind."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest
import torch

from tests.integration.helpers import cli, compose_config
from tests.integration.test_run_folder import one_line_error, snapshot
from torchrl_impper.train import split_sweep, sweep_jobs
from torchrl_impper.trainers.config import validate


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        (
            ["replay.alpha=0.6,-1"],
            "sweep job 1 of 2 (replay.alpha=-1): replay.alpha (replay.sampler's alpha): alpha must be a "
            "finite number >= 0, got alpha=-1.0; no job was started",
        ),
        (
            ["replay=uniform,perr"],
            "sweep job 1 of 2 (replay=perr): replay=perr is not an option of replay (one of: base, impper, "
            "impper_rank, impper_sn, laber, laber_rank, oracle, oracle_rank, per, per_rank, uniform); did "
            "you mean replay=per?; no job was started",
        ),
        (
            ["seed=0,1", "collector.total_frames=400,100"],
            "sweep job 1 of 4 (seed=0 collector.total_frames=100): collector.total_frames=100 must be > "
            "collector.init_random_frames=100",
        ),
    ],
    ids=["bad-value", "bad-group", "bad-budget"],
)
def test_a_bad_job_of_a_sweep_is_named_before_any_job_runs(sweep, message, tmp_path):
    line = one_line_error(cli("-m", "debug=smoke", *sweep, cwd=tmp_path))
    assert line.startswith(f"impper-train: error: {message}"), line
    assert not any(tmp_path.iterdir())  # no multirun/ folder, no job's folder


@pytest.mark.slow
def test_a_refused_sweep_into_a_named_folder_does_not_make_it(tmp_path):
    named = tmp_path / "sweep"
    line = one_line_error(cli("-m", "debug=smoke", "replay.alpha=0.6,-1", f"hydra.sweep.dir={named}"))
    assert "sweep job 1 of 2 (replay.alpha=-1)" in line and not named.exists()


def test_sweep_jobs_are_hydras_jobs_in_hydras_order():
    """The config's hydra.sweeper.params come first, as Hydra's basic sweeper puts them, and a
    command-line sweep of the same key takes its place."""
    jobs = sweep_jobs(
        ["-m", "experiment=paper_mujoco_grid", "hydra.sweeper.params.seed=7", "replay=per,impper"]
    )
    assert len(jobs) == 6 * 2
    assert [job[:3] for job in jobs[:3]] == [
        ["env=hopper", "replay=per", "seed=7"],
        ["env=hopper", "replay=impper", "seed=7"],
        ["env=walker2d", "replay=per", "seed=7"],
    ]
    assert sweep_jobs(["-m", "--cfg", "job", "seed=0,1"]) is None  # other Hydra flags: Hydra's call
    basic = "hydra/sweeper=basic"  # Hydra's default, named
    assert sweep_jobs(["-m", basic, "seed=0,1"]) == [[basic, "seed=0"], [basic, "seed=1"]]


@pytest.mark.parametrize(
    "overrides",
    [
        ["seed=0,1,2", "replay=per,impper"],
        ["replay=per,impper", "seed=range(3)", "env=cartpole", "seed=5,6"],
        ["seed=0", "replay.alpha=0.4,0.6", "+extra=a,b"],
        ["seed=interval(0,1)"],
    ],
)
def test_the_split_is_hydras_basic_sweepers(overrides):
    """The package reads no Hydra private (issue #47), so this test holds its split of a sweep
    to Hydra's own (``BasicSweeper.split_arguments``, private): a Hydra upgrade that renumbers the
    jobs fails here, not silently in the pre-check's job numbers."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parsed = OverridesParser.create().parse_overrides(overrides)
    try:
        hydras = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]
    except HydraException:  # a sweep the basic sweeper does not take
        hydras = None
    assert split_sweep(parsed) == hydras


@pytest.mark.slow
def test_a_sweep_into_a_folder_that_holds_its_jobs_runs_is_refused(tmp_path):
    proc = cli("-m", "debug=smoke", "collector.total_frames=200", "seed=0", f"hydra.sweep.dir={tmp_path}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    before = snapshot(tmp_path)
    line = one_line_error(
        cli("-m", "debug=smoke", "collector.total_frames=200", "seed=0,1", f"hydra.sweep.dir={tmp_path}")
    )
    assert line.startswith(
        f"impper-train: error: sweep job 0 of 2 (seed=0): {tmp_path / '0_impper_s0'} holds a finished run"
    )
    assert snapshot(tmp_path) == before


@pytest.mark.slow
@pytest.mark.parametrize("frames", [100, 50])
def test_a_budget_at_or_below_the_warm_up_is_refused(frames, tmp_path):
    message = (
        f"collector.total_frames={frames} must be > collector.init_random_frames=100 (the first 100 frames "
        "are random warm-up, and learning starts after them): raise collector.total_frames or lower "
        "collector.init_random_frames"
    )
    with pytest.raises(ValueError, match=f"^{message}$".replace("(", r"\(").replace(")", r"\)")):
        validate(compose_config("debug=smoke", f"collector.total_frames={frames}"))
    if frames == 100:  # the command line's one line, and no folder
        line = one_line_error(cli("debug=smoke", f"collector.total_frames={frames}", cwd=tmp_path))
        assert line == f"impper-train: error: {message}"
        assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_the_mujoco_sac_preset_with_a_budget_inside_its_warm_up_is_refused(tmp_path):
    line = one_line_error(
        cli(
            "algo=sac",
            "env=inverted_pendulum",
            "experiment=mujoco_sac",
            "collector.total_frames=2000",
            cwd=tmp_path,
        )
    )
    assert "collector.total_frames=2000 must be > collector.init_random_frames=25000" in line
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_device_cuda_without_a_gpu_is_one_line_and_no_folder(tmp_path):
    line = one_line_error(cli("debug=smoke", "device=cuda", cwd=tmp_path))
    assert line == (
        f"impper-train: error: device=cuda but this machine has no CUDA GPU (torch {torch.__version__}): use "
        "device=cpu, or run on a machine with a GPU and a CUDA build of torch"
    )
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["tensorboard", "wandb", "mlflow"])
def test_a_logger_without_its_package_is_one_line_and_no_folder(backend, tmp_path):
    if importlib.util.find_spec(backend) is not None:
        pytest.skip(f"{backend} is installed here")
    message = (
        f"logger.backend={backend} needs the {backend} package, which is not installed: pip install "
        f"{backend} (or logger.backend=csv)"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        validate(compose_config("debug=smoke", f"logger.backend={backend}"))
    if backend == "tensorboard":  # the command line's one line, and no folder
        assert one_line_error(cli("debug=smoke", f"logger.backend={backend}", cwd=tmp_path)) == (
            f"impper-train: error: {message}"
        )
        assert not any(tmp_path.iterdir())


COUNT_VALIDATIONS = """
import sys
import torchrl_impper.train as train
checked = train.validate
def counted(cfg):
    print("validate()", file=sys.stderr, flush=True)
    return checked(cfg)
train.validate = counted
train.main()
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "validations"),
    # a sweep: both jobs before Hydra starts, then job 0's own, whose failure ends the sweep
    [([], 2), (["-m", "seed=0,1"], 3)],  # Hydra takes its flags first
    ids=["run", "sweep"],
)
def test_the_command_line_validates_before_hydra_starts_and_in_each_job(args, validations, tmp_path):
    """Before Hydra starts (so that a bad value leaves nothing behind), then in the job again, as
    nothing tells a job it was checked (issue #47: no environment handoff): the job fails while it
    builds (an unknown environment), after its validation."""
    proc = subprocess.run(
        [sys.executable, "-c", COUNT_VALIDATIONS, *args, "debug=smoke", "env.name=NoSuchEnv-v0"],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert "is not a registered gymnasium environment" in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.count("validate()") == validations


# the CLI's main() in a process that then reports which of the heavy packages it loaded
LOADED_AFTER_MAIN = """
import sys
from torchrl_impper.train import main
try:
    main()
except SystemExit as stop:  # the refusal's line, as the interpreter would print it
    print(stop.code, file=sys.stderr)
print("loaded:", sorted(m for m in ("torch", "torchrl", "tensordict") if m in sys.modules))
"""


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["+collector.total_frame=3000"], "did you mean collector.total_frames?"),
        (["collector.total_frame=3000"], "did you mean collector.total_frames?"),
        (["replay=perr"], "did you mean replay=per?"),
        (["seed=abc"], "seed: Value 'abc' of type 'str' could not be converted to Integer"),
        (["algo.gamma=2"], "algo.gamma=2.0 must be in [0, 1]"),
        (["-m", "seed=0,1", "collector.total_frame=3000"], "did you mean collector.total_frames?"),
    ],
    ids=["plus-key", "typo", "option", "type", "value", "sweep"],
)
def test_a_command_line_the_config_refuses_is_refused_before_torch_loads(args, message, tmp_path):
    """The schema's and the values' own errors need neither torch nor TorchRL (issue #46: a config
    error took 6-18 s to appear, nearly all of it importing them)."""
    proc = subprocess.run(
        [sys.executable, "-c", LOADED_AFTER_MAIN, *args],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert message in proc.stderr, proc.stderr[-2000:]
    assert proc.stdout.strip() == "loaded: []"
    assert not any(tmp_path.iterdir())
