"""The package as a user who is not in this checkout gets it (issue #24): a wheel built from the
repository, installed into a fresh venv, runs ``impper-train`` from an empty folder.

The venv reuses the installed dependencies (``--system-site-packages``) and gets the wheel alone
(``--no-deps``); the test checks that the package it imports is the wheel's, not this checkout.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# composes every experiment and env preset with the installed package's own configs
COMPOSE_EVERY_PRESET = """
import torchrl_impper, torchrl_impper.train as train
from pathlib import Path
from hydra import compose, initialize_config_dir
print(torchrl_impper.__file__, torchrl_impper.__version__)
configs = Path(train.CONFIG_DIR)
groups = {g: sorted(p.stem for p in (configs / g).glob("*.yaml")) for g in ("experiment", "env")}
with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
    for group, names in groups.items():
        for name in names:
            compose(config_name="config", overrides=[f"{group}={name}"])
print("composed", sum(map(len, groups.values())))
"""


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    build = [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp / "dist")]
    subprocess.run(build, check=True, capture_output=True, timeout=300)
    (wheel,) = (tmp / "dist").glob("torchrl_impper-*.whl")
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(tmp / "venv")], check=True)
    install = [str(tmp / "venv" / "bin" / "python"), "-m", "pip", "install", "--no-deps", "-q", str(wheel)]
    # without the caller's PYTHONPATH: a checkout on it (its egg-info) reads to pip as installed
    subprocess.run(install, check=True, capture_output=True, timeout=300, env=_without_pythonpath())
    return tmp / "venv"


def _without_pythonpath() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def in_empty_folder(venv: Path, tmp_path: Path, *command: str) -> subprocess.CompletedProcess:
    env = _without_pythonpath()
    return subprocess.run(
        [str(venv / "bin" / command[0]), *command[1:]],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_the_installed_wheel_has_every_preset(venv, tmp_path):
    proc = in_empty_folder(venv, tmp_path, "python", "-c", COMPOSE_EVERY_PRESET)
    assert proc.returncode == 0, proc.stderr[-3000:]
    package, version = proc.stdout.splitlines()[0].split()
    assert Path(package).is_relative_to(venv), f"imported {package}, not the wheel's"
    assert version == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert int(proc.stdout.split("composed")[-1]) >= 30


def test_the_installed_wheel_trains_and_sweeps_from_an_empty_folder(venv, tmp_path):
    proc = in_empty_folder(venv, tmp_path, "impper-train", "debug=smoke", "hydra.run.dir=run")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "run" / "config_resolved.yaml").is_file()
    sweep = ("-m", "debug=smoke", "seed=0,1", "hydra.sweep.dir=sweep")
    proc = in_empty_folder(venv, tmp_path, "impper-train", *sweep)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = sorted((tmp_path / "sweep").glob("*/config_resolved.yaml"))
    assert [p.parent.name for p in runs] == ["0_impper_s0", "1_impper_s1"]
