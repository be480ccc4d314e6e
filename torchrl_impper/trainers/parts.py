"""What an off-policy run is made of: :func:`~.build.build` makes the :class:`Parts`, the loop
runs them, and :func:`~.checkpoints.checkpoint_components` picks what a checkpoint holds."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data.replay_buffers.scheduler import LinearScheduler
from torchrl.envs import EnvBase

from torchrl_impper.replay.schedule import ReplaySchedule
from torchrl_impper.trainers.agent import Agent
from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.fused_step import FusedStep
from torchrl_impper.trainers.update import GradientStep


@dataclass
class Collection:
    """How the loop gets its data (one of :data:`COLLECTOR_BUILDERS` makes it).

    Attributes:
        collector: TorchRL's collector.
        batches: iterates the run's batches: TensorDicts for the loop to store, or ``None`` where
            the Ray workers wrote theirs into the replay actor themselves.
        state: what a checkpoint restores on this side (the collector, the environment
            mid-episode); empty for Ray workers, which start new episodes on resume.
        after_resume: called with the restored frame count; returns a note for the user.
    """

    collector: Any
    batches: Callable[[], Iterator[TensorDictBase | None]]
    state: dict[str, Any]
    after_resume: Callable[[int], str | None]


@dataclass
class Parts:
    """Everything a run is made of, built once by :func:`build`."""

    device: torch.device
    env: EnvBase
    eval_env: EnvBase
    agent: Agent
    update: GradientStep | FusedStep | FusedReplayStep  # loss -> gradients -> clip -> optimizer step
    replay: Any  # a TensorDictReplayBuffer, or a RemoteReplayBuffer in Ray mode
    schedule: ReplaySchedule
    beta_scheduler: LinearScheduler | None  # None when the sampler has no beta (uniform replay)
    collection: Collection
    shutdown: list[Callable[[], None]] = field(default_factory=list)  # called by close(), in order

    @property
    def diagnostics(self) -> Callable[[], dict[str, Any]] | None:
        """The sampler's ``diagnostics()`` (Imp-PER's predicted sum, min_q, fallback...), if it has one."""
        return getattr(self.replay.sampler, "diagnostics", None)

    def close(self) -> None:
        """Stops the collector, then what the replay builder started (the Ray actor)."""
        self.collection.collector.shutdown()
        for stop in self.shutdown:
            stop()
