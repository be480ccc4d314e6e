"""``resume=true``: a stopped run continues under its own config, and its metrics match the
checkpoint it continues from.

``impper-train hydra.run.dir=<run folder> resume=true`` runs, outside Hydra's app, under the
config the run saved at its start (``.hydra/config.yaml``), never overwriting it
(:func:`resumed_config`). An override given with it that would change what the run computes is
refused, naming the key, the run's value and the new one; one of the run's own overrides, or one
that sets the value the run has, is accepted, as are the keys of :data:`ALLOWED_ON_RESUME`, which
change how a run reports, not what it computes.

What a checkpoint holds, and how the run continues from one (the newest that verifies, the metric
CSVs cut back to its frame), is :mod:`~torchrl_impper.trainers.checkpoints`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, cast

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_impper.config_nodes import REPLAY_COMPONENTS

# keys an override may change on resume: how the run reports and checkpoints, not what it computes
ALLOWED_ON_RESUME = (
    "progress",
    "logger.backend",
    "logger.every_frames",
    "logger.project",
    "checkpoint.every_frames",
    "checkpoint.keep_last",
    "checkpoint.trust_pickle",  # how a checkpoint is loaded, not what the run computes
)
SAVED_CONFIG = Path(".hydra") / "config.yaml"  # in the run folder, as Hydra wrote it at the start
SAVED_OVERRIDES = Path(".hydra") / "overrides.yaml"
SAVED_HYDRA = Path(".hydra") / "hydra.yaml"
RUN_LOG = "train.log"  # in the run folder (Hydra's job log, job name train): the run's messages, tracebacks
FINISHED = "finished.json"  # in the run folder, written when the run has ended by its own rule
ABSENT = "<absent>"  # the run's value of a key its config does not have


def override_key(override: str) -> str:
    """``seed`` for ``seed=3``, ``+seed=3`` or ``~seed``."""
    return override.split("=", 1)[0].lstrip("+~")


def is_resume(override: str) -> bool:
    """Whether a command-line argument asks to resume (``resume=true``, ``resume=True``, ...)."""
    key, _, value = override.partition("=")
    return key.lstrip("+") == "resume" and value.strip().lower() in ("true", "yes", "on", "1", "y")


def own_overrides(run_dir: Path) -> list[str]:
    """The overrides the run in ``run_dir`` was started with (a ``resume=`` among them dropped:
    runs resumed before this module kept it there)."""
    overrides = cast(ListConfig, OmegaConf.load(run_dir / SAVED_OVERRIDES))  # Hydra's overrides.yaml: a list
    return [o for o in overrides if override_key(o) != "resume"]


def _group_choices(run_dir: Path) -> dict[str, str]:
    """The option of each config group the run was composed with (``{"algo": "dqn", ...}``), from
    Hydra's record of the run (``.hydra/hydra.yaml``)."""
    saved = run_dir / SAVED_HYDRA
    choices = OmegaConf.select(OmegaConf.load(saved), "hydra.runtime.choices") if saved.is_file() else None
    return {str(group): str(option) for group, option in (choices or {}).items()}


def resumed_config(
    run_dir: Path, given: Sequence[str], compose: Callable[[Sequence[str]], DictConfig]
) -> tuple[DictConfig, list[str]]:
    """The config ``resume=true`` continues the run in ``run_dir`` under, and the allowed keys the
    ``given`` overrides changed (``key=value``).

    It is the run's saved config (``.hydra/config.yaml``), typed by today's schema: ``compose``
    composes the run's own overrides once, so that a key added to the schema since takes today's
    default; the replay component nodes are taken as saved, whole (a node's arguments are its
    class's constructor arguments, so none may come from configs edited since). A given override
    is then one of these, else it is refused (``ValueError``, one line naming the key, the run's
    value and the new one):

    * one of the run's own overrides, or one that sets the value the run has (nothing to do);
    * an override of a key of :data:`ALLOWED_ON_RESUME`, which is applied.

    ``given`` holds no Hydra key and no ``resume=``: the caller's (``train.py``).
    """
    if not (run_dir / SAVED_CONFIG).is_file() or not (run_dir / SAVED_OVERRIDES).is_file():
        raise ValueError(
            f"resume=true but {run_dir} holds no run to continue (no {SAVED_CONFIG}); "
            "drop resume=true to start a new run there"
        )
    own = own_overrides(run_dir)
    saved = OmegaConf.load(run_dir / SAVED_CONFIG)
    try:
        restored = cast(DictConfig, OmegaConf.merge(compose(own), saved))  # a DictConfig merge: one
    except (HydraException, OmegaConfBaseException) as err:  # e.g. an override that no longer fits
        raise ValueError(f"resume=true: {str(err).splitlines()[0]}") from None
    for name in REPLAY_COMPONENTS:
        restored.replay[name] = saved.replay[name]
    choices = _group_choices(run_dir)
    parser = OverridesParser.create()
    changed = []
    for text in given:
        if text in own:
            continue
        refusal = "drop that override, or start a new run in another folder"
        try:
            override = parser.parse_override(text)
        except HydraException as err:
            raise ValueError(f"resume=true: {text}: {str(err).splitlines()[0]}") from None
        key = override.key_or_group
        if override.is_sweep_override() or override.is_delete():
            raise ValueError(
                f"resume=true continues one run under its own config, but {text} sets no value; {refusal}"
            )
        new = override.value()
        if key in choices:  # a config group (algo=ddpg): named by the group, not by the keys it sets
            if str(new) != choices[key]:
                raise ValueError(
                    f"resume=true continues the run under its own config, but {text} changes {key} "
                    f"from {choices[key]!r} (this run) to {new!r}; {refusal}"
                )
            continue
        old = OmegaConf.select(restored, key, default=ABSENT)
        if old == new:
            continue
        if key not in ALLOWED_ON_RESUME:
            raise ValueError(
                f"resume=true continues the run under its own config, but {text} changes {key} from "
                f"{old!r} (this run) to {new!r}; {refusal}"
            )
        try:
            OmegaConf.update(restored, key, new)
        except OmegaConfBaseException as err:
            raise ValueError(f"resume=true: {text}: {str(err).splitlines()[0]}") from None
        changed.append(f"{key}={OmegaConf.select(restored, key)}")
    restored.resume = True
    return restored, changed


def held_run(run_dir: Path, *, started: bool = False) -> list[str]:
    """What in ``run_dir`` shows that a run was made there: its checkpoints, metric logs and
    finished marker, and, unless this start has begun writing (``started``: Hydra's ``.hydra/``,
    ``config_resolved.yaml`` and the run's log are this run's own then), those files too."""
    run_dir = Path(run_dir)
    held = [
        f"{name}/"
        for name in ("checkpoints", "logs")
        if (run_dir / name).is_dir() and any(p.is_file() for p in (run_dir / name).rglob("*"))
    ]
    held += [FINISHED] if (run_dir / FINISHED).exists() else []
    if not started:
        held += [".hydra/"] if (run_dir / SAVED_CONFIG).exists() else []
        held += [name for name in ("config_resolved.yaml",) if (run_dir / name).exists()]
        log = run_dir / RUN_LOG
        held += [RUN_LOG] if log.is_file() and log.stat().st_size else []
    return held


def held_run_problem(run_dir: Path, *, started: bool = False) -> str | None:
    """The one-line refusal of a new run in a folder that holds one (:func:`held_run`), or ``None``."""
    held = held_run(run_dir, started=started)
    if not held:
        return None
    result = finished_run(run_dir)
    if result is not None:
        return (
            f"{run_dir} holds a finished run ({end_line(result)}), and one folder holds one run: "
            "start a new run in another folder"
        )
    return (
        f"{run_dir} holds a run already ({', '.join(held)}), and one folder holds one run: continue it "
        f"with impper-train hydra.run.dir={run_dir} resume=true, or start a new run in another folder"
    )


def write_finished(run_dir: Path, result: dict[str, Any]) -> None:
    """Marks the run in ``run_dir`` finished (``finished.json``: its status, frames, greedy return
    and final checkpoint), written into a hidden file and renamed into place."""
    staged = Path(run_dir) / f".{FINISHED}.stage"
    staged.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    os.replace(staged, Path(run_dir) / FINISHED)


def finished_run(run_dir: Path) -> dict[str, Any] | None:
    """The result of the run in ``run_dir`` if it has ended by its own rule (its budget, or its
    solved threshold: ``finished.json``), else ``None``."""
    marker = Path(run_dir) / FINISHED
    return json.loads(marker.read_text()) if marker.is_file() else None


def end_line(result: dict[str, Any]) -> str:
    """``done: 6000 frames, greedy return 217.2`` (``solved: ...`` for a run stopped at its
    solved threshold)."""
    ret = f"greedy return {result['eval_return']:.1f}"
    if result.get("status") == "solved":
        return f"solved: {ret} at {result['frames']} frames"
    return f"done: {result['frames']} frames, {ret}"


def finished_message(run_dir: Path, result: dict[str, Any]) -> str:
    """What ``resume=true`` says of a finished run (and does nothing else)."""
    return (
        f"resume: {run_dir} is finished ({end_line(result)}); nothing to continue, nothing changed: "
        "start a new run in another folder"
    )
