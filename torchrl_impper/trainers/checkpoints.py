"""A run's checkpoints, in one room: what one holds, how it is written, and how a run continues
from one.

* **What it holds** (:func:`checkpoint_components`): the learner (loss, optimizer, policy, target
  updater), the memory and its schedule, the global RNG, the collector and the training
  environment mid-episode (:class:`EnvState`), the frames TorchRL's ``MultiStepTransform`` holds
  back (:class:`PendingFrames`), the beta annealing and the loop's counters, each under its name in
  TorchRL's :class:`~torchrl.checkpoint.Checkpoint`.
* **Writing** (:meth:`RunCheckpoints.save`): TorchRL's ``CheckpointRotation`` publishes the folder
  by an atomic rename, then ``checksums.json`` is written last
  (:mod:`~torchrl_impper.trainers.checksums`), and only then is the oldest beyond ``keep_last``
  removed.
* **Continuing** (:meth:`RunCheckpoints.restore`): the newest checkpoint that verifies, holds data
  only (no pickle, :mod:`~torchrl_impper.trainers.data_files`) and loads, each one skipped with a
  printed reason, fresh parts after a failed load; then every metric CSV is cut back to its frame
  (:func:`cut_metrics`), so nothing is logged twice.

What the command line does with ``resume=true`` (the run's own config, the overrides it may
change) is :mod:`~torchrl_impper.trainers.resume`.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState
from torchrl.collectors import Collector
from torchrl.envs import MultiStepTransform

from torchrl_impper._torchrl_compat import (
    collector_state,
    load_collector_state,
    multistep_frames,
    set_multistep_frames,
    training_env,
)
from torchrl_impper.envs.state import env_state, load_env_state
from torchrl_impper.trainers.checksums import checksum_problem, write_checksums
from torchrl_impper.trainers.data_files import pickle_problem
from torchrl_impper.trainers.frame_collector import FrameCollector

if TYPE_CHECKING:
    from torchrl_impper.trainers.parts import Parts

METRICS = Path("logs") / "metrics" / "scalars"  # in the run folder: the CSV logger's files


class EnvState:
    """The training environment mid-episode and the collector's carried step, as data, for an
    exact resume: each layer of the gymnasium env as numbers and arrays
    (:mod:`torchrl_impper.envs.state`: classic control, MuJoCo, Atari, MinAtar, the Blind
    Cliffwalk), the env transforms' buffers (``CatFrames``' last frames), the step the collector
    carries to its next batch (observation, step count, episode reward, ...) and its trajectory-id
    counter. Nothing of it is pickled. An env with a layer that has no data state (a vector env)
    restarts its episode on resume, which the trainer reports (:attr:`unsaved` says why).

    The env state of torchrl-impper 0.2 (the env object, the carried step and the ids as one
    pickle) is refused, not read: checkpoints of 0.2.0 and earlier do not load."""

    def __init__(self, collector: Collector | FrameCollector) -> None:
        self.collector = collector
        self.restored: bool | None = None
        self.unsaved = "the checkpoint holds no state of the environment"

    def state_dict(self) -> dict[str, Any]:
        env, unsaved = env_state(training_env(self.collector))
        carrier, trajectories = self._carried()
        if env is not None and not all(isinstance(v, torch.Tensor) for v in carrier.values(True, True)):
            env, unsaved = None, "the collector's carried step holds more than tensors"
        if env is None:
            return {"env": None, "unsaved": unsaved}
        return {
            "env": env,
            "transforms": self.collector.env.state_dict(),
            "carrier": carrier,
            "carrier_batch_size": list(carrier.batch_size),
            "trajectories": trajectories,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores the environment mid-episode, in place. TorchRL's ``Collector.load_state_dict``
        starts a new trajectory id for a fresh episode; the episode continues here, so its counter
        is restored as well."""
        if "env" not in state:
            raise ValueError(
                "its env state is not one this version writes (torchrl-impper 0.2.0 and earlier pickled "
                "the environment; their checkpoints do not load): start the run again in a new folder"
            )
        self.restored = state["env"] is not None
        if not self.restored:
            self.unsaved = state["unsaved"]
            return
        load_env_state(training_env(self.collector), state["env"])
        self.collector.env.load_state_dict(state["transforms"])
        carrier = tensordict_of(
            state["carrier"], state["carrier_batch_size"], device=self.collector.env.device
        )
        self._load_carried(carrier, state["trajectories"])

    def _carried(self) -> tuple[TensorDictBase, dict]:
        """The carried step and trajectory counter: FrameCollector's own, TorchRL's privates."""
        if isinstance(self.collector, FrameCollector):
            return self.collector.carried_state()
        return collector_state(self.collector)

    def _load_carried(self, carrier: TensorDictBase, trajectories: dict) -> None:
        if isinstance(self.collector, FrameCollector):
            self.collector.load_carried_state(carrier, trajectories)
        else:
            load_collector_state(self.collector, carrier, trajectories)


def tensordict_of(tree: Any, batch_size: list[int], device: Any = None) -> TensorDictBase:
    """The TensorDict a ``state_dict`` entry held: TorchRL's checkpoint stores a TensorDict as its
    nested dict of tensors and gives the dict back, so its batch size is saved beside it."""
    if isinstance(tree, TensorDictBase):
        return tree
    return TensorDict(tree, batch_size=batch_size, device=device)


class PendingFrames:
    """The last ``n_steps`` frames TorchRL's ``MultiStepTransform`` holds back until their n-step
    future arrives. Its ``state_dict`` does not keep them (a plain attribute), so a checkpoint
    holds them here: a resumed run writes the same transitions as one that never stopped.

    The frames' batch size (``[T]``, or ``[num_envs, T]``) is kept beside them, and the
    TensorDict rebuilt on load (:func:`tensordict_of`).

    The frames are put back only where their episodes continue (``episodes_continue()``: the
    environment's state, loaded before them, was restored). Where the episodes restart (an
    environment without a data state, :class:`EnvState`), the next batch starts new episodes, and
    joining the held frames to it would make n-step windows that run across the restart without a
    done flag: they are dropped, and the resume line says so (``trainers/build.py:dropped_frames``)."""

    def __init__(self, transform: MultiStepTransform, episodes_continue: Callable[[], bool]) -> None:
        self.transform, self.episodes_continue = transform, episodes_continue

    def state_dict(self) -> dict[str, Any]:
        frames = multistep_frames(self.transform)
        return {"frames": frames, "batch_size": None if frames is None else list(frames.batch_size)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        frames = state["frames"]
        if frames is not None and not isinstance(frames, TensorDictBase):
            if state.get("batch_size") is None:
                raise ValueError(
                    "n_step_frames: this checkpoint holds the pending n-step frames without their "
                    "batch size (written before torchrl-impper kept it), so they cannot be put back "
                    "exactly: start the run again in a new folder"
                )
            frames = tensordict_of(frames, state["batch_size"])
        set_multistep_frames(self.transform, frames if self.episodes_continue() else None)


def checkpoint_components(parts: Parts) -> dict[str, Any]:
    """The components a checkpoint holds (their names are the checkpoint's layout)."""
    agent = parts.agent
    components = {
        "loss": agent.loss,
        "optimizer": agent.optimizer,
        "policy": agent.policy,
        "target_updater": agent.target_updater,
        "replay": parts.replay,
        "schedule": parts.schedule,
        "rng": GlobalRNGState(),
        **parts.collection.state,
    }
    if parts.beta_scheduler is not None:
        components["beta_scheduler"] = parts.beta_scheduler
    n_step = [t for t in getattr(parts.replay, "transform", ()) if isinstance(t, MultiStepTransform)]
    if n_step:  # after env_state, which the checkpoint loads first
        env_state = parts.collection.state.get("env_state")
        components["n_step_frames"] = PendingFrames(
            n_step[0], episodes_continue=lambda: env_state is not None and env_state.restored is not False
        )
    return components


class RunCheckpoints:
    """The checkpoints of the run in ``run_dir`` (``checkpoints/``), ``keep_last`` of them kept;
    ``say`` prints (and logs) what :meth:`restore` skips; ``trust_pickle``
    (``checkpoint.trust_pickle``) loads a checkpoint whose files hold pickled objects."""

    def __init__(
        self, run_dir: Path, keep_last: int, say: Callable[[str], None], trust_pickle: bool = False
    ) -> None:
        self.run_dir, self.say, self.trust_pickle = Path(run_dir), say, trust_pickle
        self.rotation = CheckpointRotation(self.run_dir / "checkpoints", keep_last=keep_last)

    def save(self, checkpoint: Checkpoint, frames: int) -> Path:
        """Saves a checkpoint and then its ``checksums.json``, the last file written; only then is
        the oldest beyond ``keep_last`` removed, so a save stopped before its checksums still
        leaves ``keep_last`` verified checkpoints."""
        rotation = self.rotation
        saving = CheckpointRotation(
            rotation.directory, keep_last=rotation.keep_last + 1, prefix=rotation.prefix
        )
        path = saving.save(checkpoint, step=frames)
        write_checksums(path)
        rotation.prune()
        return path

    def restore(self, load: Callable[[Path], int], rebuild: Callable[[], None]) -> Path:
        """Restores the newest checkpoint that loads and returns its path. ``load(path)`` loads one
        into the run's parts and returns its frame count; ``rebuild()`` gives the run fresh parts.

        Each checkpoint's files are first checked against its ``checksums.json`` (written last by
        :meth:`save`): one with a missing, extra, truncated or altered file, or without checksums,
        is skipped before anything of it loads, with a printed reason naming the file. So is one
        with a file that holds more than data (a pickle that could run code when loaded,
        :func:`~torchrl_impper.trainers.data_files.pickle_problem`), unless ``trust_pickle``. A
        checkpoint that verifies but does not load (a manifest or payload this version cannot
        read) is also skipped, and the next older one is tried on fresh parts: a failed load may
        have restored some components already (and TorchRL's ``PrioritizedSampler.loads`` cannot
        load twice), so nothing of it remains. TorchRL writes each checkpoint into a hidden
        staging folder and renames it into place when complete, so a save killed halfway never
        becomes a checkpoint; its staging folder is removed here. Every metric CSV is then cut
        back to the loaded checkpoint's frame (:func:`cut_metrics`). Raises ``FileNotFoundError``
        when no checkpoint loads.
        """
        directory, prefix = self.rotation.directory, self.rotation.prefix
        for unfinished in sorted(directory.glob(f".{prefix}-*.stage-*")):
            self.say(f"resume: removing {unfinished.name}, a save that never finished")
            shutil.rmtree(unfinished, ignore_errors=True)
        recognised = self.rotation.checkpoints()
        failures = []
        for path in sorted(directory.iterdir()) if directory.is_dir() else ():
            if re.fullmatch(rf"{re.escape(prefix)}-\d+(\.torchrl)?", path.name) and path not in recognised:
                problem = checksum_problem(path) if path.is_dir() else None
                reason = "no readable checkpoint manifest" + (f"; {problem}" if problem else "")
                self.say(f"resume: skipped {path} ({reason})")
                failures.append(f"{path.name} ({reason})")
        if not recognised:
            found = f": {'; '.join(failures)}" if failures else ""
            raise FileNotFoundError(f"resume=true but no checkpoint in {directory} loads{found}")
        loaded_into = False  # whether a failed load may have restored some components already
        for path in reversed(recognised):
            problem = checksum_problem(path) or (None if self.trust_pickle else pickle_problem(path))
            if problem:  # before anything of it loads
                self.say(f"resume: skipped {path} ({problem})")
                failures.append(f"{path.name} ({problem})")
                continue
            if loaded_into:
                rebuild()
            try:
                frames = load(path)
            except Exception as err:  # CheckpointError, or a payload that fails to parse
                reason = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
                self.say(f"resume: skipped {path} ({reason})")
                failures.append(f"{path.name} ({reason})")
                loaded_into = True
                continue
            self.say(f"resume: continuing from {path} ({frames} frames)")
            files, rows = cut_metrics(self.run_dir / METRICS, frames)
            if rows:
                self.say(f"resume: cut {files} metric files back to frame {frames} ({rows} rows after it)")
            return path
        raise FileNotFoundError(f"resume=true but no checkpoint in {directory} loads: {'; '.join(failures)}")


def cut_metrics(scalars: Path, frames: int) -> tuple[int, int]:
    """Cuts every metric CSV under ``scalars`` (``frame,value`` rows) back to its rows up to
    ``frames``, the checkpoint a run resumes from: a run logs a frame's metrics before it saves
    that frame's checkpoint, so what comes after was logged by the run that is being continued
    and will be logged again. A torn last row (a kill while writing) goes too. Returns the files
    cut and the rows dropped."""
    files = rows = 0
    for path in sorted(scalars.rglob("*.csv")) if scalars.is_dir() else ():
        lines = path.read_text().splitlines(keepends=True)
        kept = 0
        for line in lines:
            frame, comma, _ = line.partition(",")
            if not (comma and line.endswith("\n") and frame.isdigit() and int(frame) <= frames):
                break
            kept += 1
        if kept < len(lines):
            staged = path.with_name(f".{path.name}.cut")
            staged.write_text("".join(lines[:kept]))
            os.replace(staged, path)
            files, rows = files + 1, rows + len(lines) - kept
    return files, rows


def last_logged(scalars: Path, name: str) -> tuple[int, float] | None:
    """The last ``(frame, value)`` row of the metric ``name`` (``eval/return``) under ``scalars``,
    or ``None`` when it was never logged."""
    path = scalars / f"{name}.csv"
    rows = [line.split(",") for line in path.read_text().splitlines() if line] if path.is_file() else []
    return (int(rows[-1][0]), float(rows[-1][1])) if rows else None
