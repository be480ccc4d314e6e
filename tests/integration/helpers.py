"""Composing the real Hydra config and running the real CLI."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from torchrl_impper.train import CONFIG_DIR

CONFIGS = Path(CONFIG_DIR)
# every replay scheme the trainer can run: one YAML each (base.yaml holds their shared fields)
# metric prefixes that measure the machine (seconds, bytes of RSS), not what a run computes: a
# resumed run logs them at the same frames, with other values
MEASURED = ("time/", "memory/")
REPLAY_SCHEMES = sorted(p.stem for p in (CONFIGS / "replay").glob("*.yaml") if p.stem != "base")


SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def load_script(relative: str) -> ModuleType:
    """The script ``scripts/<relative>`` (a study or a benchmark, not a package module) as a module,
    registered in ``sys.modules`` under its stem (dataclasses and pickling look it up there)."""
    path = SCRIPTS / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = sys.modules[path.stem] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def compose_config(*overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def cli(*args: str, timeout: float = 240, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "torchrl_impper.train", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every logged scalar of a run: name -> [(frame, value), ...]."""
    root = run_dir / "logs" / "metrics" / "scalars"
    out = {}
    for path in sorted(root.rglob("*.csv")):
        rows = [line.split(",") for line in path.read_text().split()]
        out[str(path.relative_to(root).with_suffix(""))] = [(int(f), float(v)) for f, v in rows]
    return out
