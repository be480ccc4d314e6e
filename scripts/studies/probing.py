"""The real trainer, probed: what ``priority_probes.py`` and ``rank_probes.py`` share."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

Probe = Callable[[Run, np.random.Generator], dict]


class ProbedTrainer(Run):
    """The real trainer; every ``probe_every`` gradient steps ``probe(trainer, rng)`` records one
    probe under ``torch.no_grad()``, with its own generator (seeded from the run's seed), so that
    probing leaves the run's randomness alone."""

    def __init__(self, cfg, run_dir: Path, probe_every: int, probe: Probe) -> None:
        super().__init__(cfg, run_dir)
        self.probe_every, self.probe_fn = probe_every, probe
        self.probe_rng = np.random.default_rng(cfg.seed + 12345)
        self.records: list[dict] = []

    def train_step(self) -> dict[str, float]:
        logs = super().train_step()
        if self.counters.updates % self.probe_every == 0:
            with torch.no_grad():
                self.records.append(self.probe_fn(self, self.probe_rng))
        return logs


def train_probed(overrides: list[str], probe_every: int, probe: Probe, label: str):
    """Trains ``compose_job(overrides)`` in a throwaway run folder, probed; returns the config, the
    trainer's final result and the probes. A run stopped by a signal is not a finished run: it
    records nothing and exits naming ``label``."""
    cfg = compose_job(overrides)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = ProbedTrainer(cfg, Path(tmp), probe_every, probe)
        result = trainer.train()
    if trainer.stop_signal is not None:
        raise SystemExit(f"{label}: stopped by signal {trainer.stop_signal}; nothing recorded")
    return cfg, result, trainer.records
