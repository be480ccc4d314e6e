"""What ``resume=true`` continues a run under (issue #47): the run's saved config, plus only the
overrides that change how it reports (``ALLOWED_ON_RESUME``); any other that would change what it
computes is refused in one line naming the key, the run's value and the new one, and the saved
files are left as they were. Checked on the files Hydra writes into a run folder, composed here
from the real configs (``.hydra/config.yaml``, ``overrides.yaml``, ``hydra.yaml``)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from torchrl_impper.train import RESUME_FROM_CONFIG, check_run, compose_job
from torchrl_impper.trainers.resume import ALLOWED_ON_RESUME, resumed_config

OWN = ["debug=smoke", "replay=per", "seed=3"]


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """A run folder as Hydra leaves it at a run's start, for the overrides ``OWN``."""
    saved = tmp_path / ".hydra"
    saved.mkdir()
    OmegaConf.save(OmegaConf.create({"hydra": compose_job(OWN, with_hydra=True).hydra}), saved / "hydra.yaml")
    OmegaConf.save(compose_job(OWN), saved / "config.yaml")
    OmegaConf.save(OmegaConf.create(OWN), saved / "overrides.yaml")
    return tmp_path


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def resumed(run_dir: Path, *given: str):
    return resumed_config(run_dir, list(given), compose_job)


def test_the_runs_own_overrides_and_its_own_values_change_nothing(run_dir):
    cfg, changed = resumed(run_dir, *OWN, "seed=3", "replay=per", "collector.frames_per_batch=10")
    assert changed == [] and cfg.resume is True
    saved = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    saved.resume = True
    assert OmegaConf.to_container(cfg, resolve=True) == OmegaConf.to_container(saved, resolve=True)


def test_reporting_keys_are_applied_with_their_types(run_dir):
    assert {"logger.every_frames", "progress"} <= set(ALLOWED_ON_RESUME)
    assert compose_job(OWN).progress is False  # debug=smoke's
    cfg, changed = resumed(run_dir, "logger.every_frames=70", "progress=true")
    assert cfg.logger.every_frames == 70 and cfg.progress is True
    assert changed == ["logger.every_frames=70", "progress=True"]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("seed=1", "but seed=1 changes seed from 3 (this run) to 1; "),
        ("replay.alpha=0.9", "but replay.alpha=0.9 changes replay.alpha from 0.6 (this run) to 0.9; "),
        ("algo=ddpg", "but algo=ddpg changes algo from 'dqn' (this run) to 'ddpg'; "),
        ("replay=impper", "but replay=impper changes replay from 'per' (this run) to 'impper'; "),
        ("+extra.key=1", "but +extra.key=1 changes extra.key from '<absent>' (this run) to 1; "),
    ],
)
def test_an_override_that_changes_what_the_run_computes_is_refused(run_dir, override, message):
    before = files(run_dir)
    with pytest.raises(ValueError, match="^resume=true continues the run under its own config") as err:
        resumed(run_dir, "logger.every_frames=70", override)
    assert message in str(err.value) and str(err.value).endswith(
        "drop that override, or start a new run in another folder"
    )
    assert files(run_dir) == before
    cfg, _ = resumed(run_dir, "logger.every_frames=70")  # and the next valid call works
    assert cfg.logger.every_frames == 70


@pytest.mark.parametrize("override", ["seed=0,1", "~seed"])
def test_a_sweep_or_a_deletion_is_refused(run_dir, override):
    with pytest.raises(ValueError, match=f"but {override} sets no value"):
        resumed(run_dir, override)


def test_a_folder_without_a_run_is_refused(tmp_path):
    with pytest.raises(ValueError, match="holds no run to continue"):
        resumed(tmp_path, "progress=false")


def test_resume_set_other_than_as_typed_on_the_command_line_is_refused():
    """``resume="true"`` is not the command-line resume (``main()`` reads that one as typed) but
    composes to ``resume: true``: refused before anything is made, not run as a new run."""
    with pytest.raises(ValueError, match=f"^{re.escape(RESUME_FROM_CONFIG)}$"):
        check_run(['resume="true"'])
