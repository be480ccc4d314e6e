"""Run folders (one ``impper-train`` run each, e.g. a Hydra multirun's job folders) as data.

A run folder holds ``config_resolved.yaml`` (written by the trainer before it starts) and the CSV
logger's scalars under ``logs/metrics/scalars/<name>.csv`` (``frame,value`` rows).
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
from omegaconf import DictConfig, OmegaConf

CONFIG_FILE = "config_resolved.yaml"


@dataclass
class Run:
    path: Path
    config: DictConfig
    scalars: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (frames, values)

    def get(self, key: str) -> object:
        """A config value by dotted key, e.g. ``run.get("replay.name")``."""
        return OmegaConf.select(self.config, key, throw_on_missing=True)

    def curve(self, metric: str) -> tuple[np.ndarray, np.ndarray]:
        if metric not in self.scalars:
            raise KeyError(f"{self.path}: no scalar {metric!r}; it has {sorted(self.scalars)}")
        return self.scalars[metric]


def train_in_subprocess(overrides: Sequence[str], run_dir: Path) -> tuple[subprocess.CompletedProcess, float]:
    """Runs the README's command, ``python -m torchrl_impper.train <overrides>``, into ``run_dir``;
    returns the finished process (output captured) and its wall-clock seconds."""
    command = [sys.executable, "-m", "torchrl_impper.train", *overrides, f"hydra.run.dir={run_dir}"]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True)
    return proc, time.perf_counter() - start


def read_scalars(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar the CSV logger wrote: name -> (frames, values), in logging order."""
    root = Path(run_dir) / "logs" / "metrics" / "scalars"
    out = {}
    for path in sorted(root.rglob("*.csv")):
        rows = np.loadtxt(path, delimiter=",", ndmin=2)
        out[str(path.relative_to(root).with_suffix(""))] = (rows[:, 0].astype(np.int64), rows[:, 1])
    return out


def find_runs(*roots: Path) -> list[Run]:
    """Every run folder under ``roots`` (searched recursively), sorted by path."""
    folders = sorted({p.parent for root in roots for p in Path(root).rglob(CONFIG_FILE)})
    if not folders:
        raise FileNotFoundError(f"no run folder ({CONFIG_FILE}) under {', '.join(map(str, roots))}")
    return [
        Run(folder, cast(DictConfig, OmegaConf.load(folder / CONFIG_FILE)), read_scalars(folder))  # a mapping
        for folder in folders
    ]


def group_runs(runs: list[Run], *keys: str) -> dict[tuple, list[Run]]:
    """Runs grouped by the values of config ``keys`` (e.g. ``"env.name", "replay.name"``)."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault(tuple(run.get(key) for key in keys), []).append(run)
    return groups


def curves_on_grid(runs: list[Run], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, values[run, point])`` on the frames every run logged (runs cut to the shortest)."""
    curves = [run.curve(metric) for run in runs]
    common = curves[0][0]
    for frames, _ in curves[1:]:
        common = np.intersect1d(common, frames)
    if common.size == 0:
        raise ValueError(f"the runs share no logged frame for {metric!r}")
    values = np.stack([vals[np.searchsorted(frames, common)] for frames, vals in curves])
    return common, values
