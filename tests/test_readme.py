"""The README's pipeline examples (DQN, then SAC) run as written, and so does every
``impper-train`` command of its shell blocks (issue #33): each is composed and every job of it
validated as written; the ones no other test runs run here under ``debug=smoke``, and each of the
others names the test that runs it."""

from __future__ import annotations

import importlib
import math
import re
import shlex
import warnings
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_blocks(heading: str) -> list[str]:
    """The python blocks of one ``## heading`` section, in order."""
    section = README.read_text().split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def run_block(index: int) -> dict:
    """Runs the block; it must end without torch's warning of a ``float()`` of a tensor that
    requires grad (the closing print detaches, issue #33)."""
    namespace: dict = {}
    block = readme_blocks("Use it in your own TorchRL pipeline")[index]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exec(compile(block, "README.md", "exec"), namespace)
    assert not [w for w in caught if "requires_grad=True to a scalar" in str(w.message)]
    return namespace


def test_the_section_has_the_dqn_and_the_sac_example():
    blocks = readme_blocks("Use it in your own TorchRL pipeline")
    assert [("DQNLoss(" in b, "SACLoss(" in b) for b in blocks] == [(True, False), (False, True)]


def test_own_pipeline_example_runs(capsys):
    namespace = run_block(0)
    out = namespace["out"]
    assert math.isfinite(float(out["loss"]))
    assert 0 < float(out["w_mean"]) <= 32**0.5
    assert namespace["replay"].sampler.fallback in (None, "rank-deficient fit")  # swept (K > run: once)
    assert namespace["replay"].writer.clock == 1000


def test_sac_example_runs_and_weights_only_the_critic(capsys):
    namespace = run_block(1)
    out, loss = namespace["out"], namespace["loss"]
    assert loss.weighted_keys == ("loss_qvalue",)
    assert {"loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"} <= set(out.keys())
    assert all(math.isfinite(float(out[key])) for key in ("loss_qvalue", "loss_actor", "loss_alpha"))
    assert 0 < float(out["w_mean"]) <= 64**0.5
    assert namespace["replay"].sampler.fallback in (None, "rank-deficient fit")  # swept (K > run: once)
    assert namespace["replay"].writer.clock == 400
    batch = namespace["batch"]  # the last one: one |td| per item, as SAC wrote it
    assert batch["td_error"].shape == (64,) and (batch["td_error"] >= 0).all()


# ------------------------------------------------------------------ the README's commands
#: what a placeholder of the README stands for here
PLACEHOLDERS = {"<run folder>": "{run_dir}", "<p>": "debug"}
#: README command -> the test that runs it under ``debug=smoke`` (or a grid job of it)
RUN_ELSEWHERE = {
    "impper-train": "tests/integration/test_cli.py::test_cli_run_writes_config_metrics_and_checkpoints",
    "impper-train replay=per seed=3": "tests/integration/test_cli.py::test_smoke_run_every_algo_and_replay",
    "impper-train algo=ddpg env=inverted_pendulum": (
        "tests/integration/test_cli.py::test_smoke_run_every_algo_and_replay"
    ),
    "impper-train -m replay=uniform,per,impper seed=0,1,2 hydra/launcher=impper_joblib": (
        "tests/integration/test_cli.py::test_cli_sweep_two_by_two_with_the_project_joblib_preset"
    ),
    "impper-train experiment=paper_atari env=pong": (
        "tests/integration/test_paper_grid.py::test_one_job_of_the_atari_grid_runs_with_tiny_budgets"
    ),
    "impper-train -m replay=per,impper seed=0,1,2 hydra.sweep.dir=multirun/mine": (
        "tests/integration/test_plot.py::test_report_prints_one_row_per_scheme_with_the_iqm_of_the_runs"
    ),
    "impper-train collector.backend=ray collector.num_workers=2 replay.backend=ray": (
        "tests/integration/test_distributed.py::test_distributed_cartpole_two_writers_one_learner"
    ),
}
#: run by this module (``debug=smoke``)
RUN_HERE = (
    "impper-train replay.n_steps=3 collector.num_envs=2",
    "impper-train experiment=mujoco_sac env=hopper",
    "impper-train hydra.run.dir=<run folder> resume=true",
)
#: the README says these are not run here (they need a Ray cluster or SLURM): composed only
NEEDS_A_CLUSTER = (
    "impper-train collector.backend=ray collector.num_workers=16 collector.frames_per_batch=160 "
    "replay.backend=ray ray.address=auto",
    "impper-train -m experiment=paper_atari_grid hydra/launcher=impper_slurm hydra.launcher.partition=<p>",
)


def readme_commands() -> list[str]:
    """Every ``impper-train`` line of the README's ``bash`` blocks, without its comment."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)
    lines = (line.split("#", 1)[0].strip() for block in blocks for line in block.splitlines())
    return [" ".join(line.split()) for line in lines if line.startswith("impper-train")]


def arguments(command: str, run_dir: Path | str = "outputs/readme") -> list[str]:
    for placeholder, value in PLACEHOLDERS.items():
        command = command.replace(placeholder, value.format(run_dir=run_dir))
    return shlex.split(command)[1:]


def compose_job(overrides: list[str]):
    from torchrl_impper.train import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3", job_name="train"):
        return compose(config_name="config", overrides=overrides, return_hydra_config=True)


def jobs(args: list[str]) -> list[list[str]]:
    """The overrides of each job ``args`` runs: one, or each job of a ``-m`` sweep (the config's
    ``hydra.sweeper.params`` and the command line's), as Hydra's basic sweeper expands them."""
    if "-m" not in args:
        return [args]
    overrides = [arg for arg in args if arg != "-m"]
    parser = OverridesParser.create()
    shared = compose_job(
        [o.input_line for o in parser.parse_overrides(overrides) if not o.is_sweep_override()]
    )
    params = [f"{key}={value}" for key, value in (shared.hydra.sweeper.get("params") or {}).items()]
    batches = BasicSweeper.split_arguments(parser.parse_overrides([*params, *overrides]), None)
    return [job for batch in batches for job in batch]


def covering(every: list[list[str]], most: int = 12) -> list[list[str]]:
    """``every`` job, or past ``most`` jobs the ones that first give a value (a grid of 150 jobs:
    each env, scheme and seed at least once, 16 jobs)."""
    if len(every) <= most:
        return every
    kept, seen = [], set()
    for job in every:
        if not set(job) <= seen:
            kept.append(job)
            seen.update(job)
    return kept


def test_every_readme_command_is_run_by_a_test_or_said_to_need_a_cluster():
    commands = readme_commands()
    assert len(commands) == len(set(commands)) >= 10
    assert sorted(commands) == sorted([*RUN_ELSEWHERE, *RUN_HERE, *NEEDS_A_CLUSTER])
    root = README.parent
    for node in RUN_ELSEWHERE.values():
        path, name = node.split("::")
        module = importlib.import_module(path.removesuffix(".py").replace("/", "."))
        assert callable(getattr(module, name, None)), f"{node} is not a test"
        assert (root / path).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("command", readme_commands())
def test_every_readme_command_composes_and_each_job_validates_as_written(command, tmp_path):
    """As written: without ``debug=smoke``, so a budget, a batch or an env count that does not fit
    fails here (the n-step line's ``collector.num_envs=4`` against ``frames_per_batch=10`` did)."""
    from torchrl_impper.trainers.config import validate

    every = jobs(arguments(command, tmp_path))
    assert every
    for job in covering(every):
        validate(compose_job(job))


@pytest.mark.slow
def test_the_n_step_line_trains_and_the_resume_line_continues_it(tmp_path):
    from tests.integration.helpers import cli

    run_dir = tmp_path / "run"
    proc = cli(*arguments(RUN_HERE[0]), "debug=smoke", f"hydra.run.dir={run_dir}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "done: 400 frames" in proc.stdout
    # redirected: no colour codes, no TorchRL INFO lines (issue #33)
    assert "\x1b[" not in proc.stdout + proc.stderr and "[torchrl][INFO]" not in proc.stdout
    proc = cli(*arguments(RUN_HERE[2], run_dir))
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_the_mujoco_sac_line_trains(tmp_path):
    from tests.integration.helpers import compose_config
    from torchrl_impper.train import run

    cfg = compose_config(*arguments(RUN_HERE[1]), "debug=smoke", "eval.max_steps=50")
    assert run(cfg, tmp_path)["frames"] == 400
