"""The package as a user who is not in this checkout gets it (issue #24): a wheel built from the
repository, installed into a fresh venv, runs ``impper-train`` from an empty folder.

The venv reuses the caller's installed dependencies and gets the wheel alone (``--no-deps``); the
test checks that the package it imports is the wheel's, not this checkout. ``--system-site-packages``
alone links the *base* interpreter's site-packages, which inside a venv lacks what the venv holds
(issue #33: "No module named 'torch'"), so a ``.pth`` file in the new venv adds the running
interpreter's own site directories (``site.getsitepackages()``, and the user site where it is
enabled) after the venv's own: the same packages in a venv, a conda env or neither.
"""

from __future__ import annotations

import json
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
    make_venv(tmp / "venv")
    install = [str(tmp / "venv" / "bin" / "python"), "-m", "pip", "install", "--no-deps", "-q", str(wheel)]
    # without the caller's PYTHONPATH: a checkout on it (its egg-info) reads to pip as installed
    subprocess.run(install, check=True, capture_output=True, timeout=300, env=_without_pythonpath())
    return tmp / "venv"


SITE_DIRS = (
    "import json, site; user = [site.getusersitepackages()] if site.ENABLE_USER_SITE else []; "
    "print(json.dumps([*site.getsitepackages(), *user]))"
)


def make_venv(path: Path, python: str = sys.executable, *, with_pip: bool = True) -> Path:
    """``python -m venv --system-site-packages path``, which sees ``python``'s own packages: a
    ``_caller_site.pth`` in the new venv passes each of ``python``'s site directories (a venv's,
    a conda env's or the system's; the user site where ``python`` reads it) to
    ``site.addsitedir``, so their ``.pth`` files (editable installs) are read as ``python`` reads
    them, after the new venv's own site-packages."""
    options = [] if with_pip else ["--without-pip"]
    subprocess.run([python, "-m", "venv", "--system-site-packages", *options, str(path)], check=True)
    dirs = json.loads(subprocess.run([python, "-c", SITE_DIRS], **CHECKED).stdout)
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    own = Path(subprocess.run([str(path / "bin" / "python"), "-c", purelib], **CHECKED).stdout.strip())
    lines = [f"import site; site.addsitedir({d!r})" for d in dirs if Path(d).is_dir()]
    (own / "_caller_site.pth").write_text("".join(f"{line}\n" for line in lines))
    return path


CHECKED = {"check": True, "capture_output": True, "text": True, "timeout": 120}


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


@pytest.mark.slow
def test_the_installed_wheel_has_every_preset(venv, tmp_path):
    proc = in_empty_folder(venv, tmp_path, "python", "-c", COMPOSE_EVERY_PRESET)
    assert proc.returncode == 0, proc.stderr[-3000:]
    package, version = proc.stdout.splitlines()[0].split()
    assert Path(package).is_relative_to(venv), f"imported {package}, not the wheel's"
    assert version == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert int(proc.stdout.split("composed")[-1]) >= 30


@pytest.mark.slow
def test_the_installed_wheel_trains_and_sweeps_from_an_empty_folder(venv, tmp_path):
    proc = in_empty_folder(venv, tmp_path, "impper-train", "debug=smoke", "hydra.run.dir=run")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "run" / "config_resolved.yaml").is_file()
    sweep = ("-m", "debug=smoke", "seed=0,1", "hydra.sweep.dir=sweep")
    proc = in_empty_folder(venv, tmp_path, "impper-train", *sweep)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = sorted((tmp_path / "sweep").glob("*/config_resolved.yaml"))
    assert [p.parent.name for p in runs] == ["0_impper_s0", "1_impper_s1"]


def test_a_venv_made_inside_a_venv_sees_the_outer_venvs_packages(tmp_path):
    """Issue #33: ``--system-site-packages`` from a venv's interpreter links the base
    interpreter's site-packages, not the venv's; the wheel's venv must see the venv's."""
    outer = tmp_path / "outer"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(outer)], check=True)
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    outer_site = Path(
        subprocess.run([str(outer / "bin" / "python"), "-c", purelib], **CHECKED).stdout.strip()
    )
    (outer_site / "only_in_the_outer_venv.py").write_text("HERE = True\n")
    inner = make_venv(tmp_path / "inner", str(outer / "bin" / "python"), with_pip=False)
    probe = "import json, only_in_the_outer_venv as m, sys; print(m.__file__); print(json.dumps(sys.path))"
    proc = subprocess.run([str(inner / "bin" / "python"), "-c", probe], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert Path(proc.stdout.splitlines()[0]).parent == outer_site
    path = json.loads(proc.stdout.splitlines()[1])  # the inner venv's own site-packages comes first
    assert path.index(str(outer_site)) > min(i for i, d in enumerate(path) if d.startswith(str(inner)))
