"""The paper-scale grids: what they expand to, and one tiny-budget job of the Atari grid."""

from __future__ import annotations

import math

import pytest
from hydra import compose, initialize_config_dir

from tests.integration.helpers import cli
from torchrl_impper.train import CONFIG_DIR
from torchrl_impper.trainers.config import validate

pytestmark = pytest.mark.slow  # every test here takes seconds (CONTRIBUTING.md, tiers)

GRIDS = {"paper_atari_grid": (10, 150, 15_000_000), "paper_mujoco_grid": (6, 90, 1_000_000)}


def grid_config(name: str, *overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(
            config_name="config", overrides=[f"experiment={name}", *overrides], return_hydra_config=True
        )


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_grid_expands_to_the_papers_runs_and_every_job_validates(name):
    tasks, jobs, frames = GRIDS[name]
    params = grid_config(name).hydra.sweeper.params
    values = {key: str(value).split(",") for key, value in params.items()}
    assert len(values["env"]) == tasks and values["replay"] == ["uniform", "per", "impper"]
    assert values["seed"] == ["0", "1", "2", "3", "4"]
    assert math.prod(map(len, values.values())) == jobs
    for env in values["env"]:
        cfg = grid_config(name, f"env={env}", "replay=impper")
        validate(cfg)
        assert cfg.collector.total_frames == frames


def test_one_job_of_the_atari_grid_runs_with_tiny_budgets(tmp_path):
    proc = cli(
        "-m",
        "experiment=paper_atari_grid",
        "debug=smoke",
        "hydra.sweeper.params.env=pong",
        "hydra.sweeper.params.replay=impper",
        "hydra.sweeper.params.seed=0",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "done: 400 frames" in proc.stdout
    assert (tmp_path / "ALE" / "Pong-v5" / "impper_s0" / "config_resolved.yaml").exists()
