"""``resume=true``: a stopped run continues under its own config, and its metrics match the
checkpoint it continues from.

``impper-train hydra.run.dir=<run folder> resume=true`` reads the overrides the run was started
with (``<run folder>/.hydra/overrides.yaml``, which Hydra wrote then) and runs under the config it
saved (``.hydra/config.yaml``), never overwriting either. An override given with ``resume=true``
that would change what the run computes is refused, naming the key, the run's value and the new
one; one that repeats the run's own value is accepted, as are the keys of
:data:`ALLOWED_ON_RESUME`, which change how a run reports, not what it computes.

What a checkpoint holds, and how the run continues from one (the newest that verifies, the metric
CSVs cut back to its frame), is :mod:`~torchrl_impper.trainers.checkpoints`.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, cast

from hydra.errors import HydraException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_impper.trainers.checkpoints import METRICS, last_logged
from torchrl_impper.trainers.checksums import CHECKSUMS
from torchrl_impper.trainers.config import REPLAY_COMPONENTS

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
FINISHED = "finished.json"  # in the run folder, written when the run has ended by its own rule


def override_key(override: str) -> str:
    """``seed`` for ``seed=3``, ``+seed=3`` or ``~seed``."""
    return override.split("=", 1)[0].lstrip("+~")


def is_resume(override: str) -> bool:
    """Whether a command-line argument asks to resume (``resume=true``, ``resume=True``, ...)."""
    key, _, value = override.partition("=")
    return key.lstrip("+") == "resume" and value.strip().lower() in ("true", "yes", "on", "1", "y")


def _hydra_argument(override: str) -> bool:
    return override.startswith(("hydra.", "hydra/"))


def _leaves(cfg: DictConfig) -> dict[str, Any]:
    """Every resolved value of ``cfg`` by dotted key (lists are values)."""
    out: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            out[prefix[:-1]] = node

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return out


def _changes(before: DictConfig, after: DictConfig) -> list[tuple[str, Any, Any]]:
    """``(key, value before, value after)`` for every key whose resolved value differs."""
    old, new = _leaves(before), _leaves(after)
    absent = "<absent>"
    return [
        (key, old.get(key, absent), new.get(key, absent))
        for key in sorted(old.keys() | new.keys())
        if old.get(key, absent) != new.get(key, absent)
    ]


def own_overrides(run_dir: Path) -> list[str]:
    """The overrides the run in ``run_dir`` was started with (a ``resume=`` among them dropped:
    runs resumed before this module kept it there)."""
    overrides = cast(ListConfig, OmegaConf.load(run_dir / SAVED_OVERRIDES))  # Hydra's overrides.yaml: a list
    return [o for o in overrides if override_key(o) != "resume"]


def _composed(compose: Callable[[Sequence[str]], DictConfig], overrides: Sequence[str]) -> DictConfig:
    try:
        return compose(overrides)
    except (HydraException, OmegaConfBaseException) as err:  # e.g. an override that no longer fits
        raise ValueError(f"resume=true: {str(err).splitlines()[0]}") from None


def resume_arguments(argv: Sequence[str], compose: Callable[[Sequence[str]], DictConfig]) -> list[str]:
    """The command line Hydra runs for ``argv`` (``resume=true``, one run): the run's own
    overrides, then the given ones that change nothing it computes, then the Hydra arguments,
    with ``hydra.output_subdir=null`` so that Hydra leaves the saved ``.hydra/`` alone.

    ``compose`` composes a list of overrides into the job config. Raises ``ValueError`` (one line)
    when there is no run to resume in the folder, or an override would change what it computes.
    """
    run_dirs = [arg.split("=", 1)[1] for arg in argv if arg.startswith("hydra.run.dir=")]
    if not run_dirs:
        raise ValueError(
            "resume=true needs the run folder: impper-train hydra.run.dir=<run folder> resume=true"
        )
    run_dir = Path(run_dirs[-1])
    if not (run_dir / SAVED_CONFIG).is_file() or not (run_dir / SAVED_OVERRIDES).is_file():
        raise ValueError(
            f"resume=true but {run_dir} holds no run to continue (no {SAVED_CONFIG}); "
            "drop resume=true to start a new run there"
        )
    own = own_overrides(run_dir)
    given = [a for a in argv if not _hydra_argument(a) and override_key(a) != "resume" and a not in own]
    before = _composed(compose, own)
    for override in given:
        changes = _changes(before, _composed(compose, [*own, override]))
        refused = [change for change in changes if change[0] not in ALLOWED_ON_RESUME]
        group = override_key(override)
        if refused and all(change[0].startswith(f"{group}.") for change in refused):
            # a config group (algo=ddpg): named by the group, not by the keys it sets
            raise ValueError(
                f"resume=true continues the run under its own config, but {override} changes {group} "
                f"from {_group_choice(run_dir, group, own)!r} (this run) to {override.split('=', 1)[1]!r} "
                f"({len(refused)} keys); drop that override, or start a new run in another folder"
            )
        if refused:  # named by the override's own key where it is one of them
            key, old, new = min(refused, key=lambda change: change[0] != group)
            more = f" (and {len(refused) - 1} more)" if len(refused) > 1 else ""
            raise ValueError(
                f"resume=true continues the run under its own config, but {override} changes {key} "
                f"from {old!r} (this run) to {new!r}{more}; drop that override, or start a new run "
                "in another folder"
            )
    hydra = [a for a in argv if _hydra_argument(a) and not a.startswith("hydra.output_subdir=")]
    return [*own, *given, *hydra, "resume=true", "hydra.output_subdir=null"]


def _group_choice(run_dir: Path, group: str, own: Sequence[str]) -> str:
    """The option of the config group ``group`` the run was composed with (``dqn`` for ``algo``):
    from Hydra's record of the run (``.hydra/hydra.yaml``), else from its overrides."""
    saved = run_dir / SAVED_HYDRA
    choices = OmegaConf.select(OmegaConf.load(saved), "hydra.runtime.choices") if saved.is_file() else None
    if choices is not None and group in choices:
        return str(choices[group])
    given = [o.split("=", 1)[1] for o in own if override_key(o) == group and "=" in o]
    return given[-1] if given else "its default"


def restored_config(cfg: DictConfig, run_dir: Path, task: Sequence[str]) -> tuple[DictConfig, list[str]]:
    """The run's saved config, typed by today's schema (``cfg``, composed from ``task``: the run's
    own overrides, then those given with ``resume=true``, as :func:`resume_arguments` puts them),
    with the values the given ones set for :data:`ALLOWED_ON_RESUME` keys.

    The replay component nodes are taken as saved, whole: a node's arguments are its class's
    constructor arguments, so none may come from configs edited since. Returns the config and
    the allowed keys that changed (``key=value``).
    """
    given = list(task)[len(own_overrides(run_dir)) :]
    saved = OmegaConf.load(run_dir / SAVED_CONFIG)
    restored = cast(DictConfig, OmegaConf.merge(cfg, saved))  # cfg is a DictConfig: so is the merge
    for name in REPLAY_COMPONENTS:
        restored.replay[name] = saved.replay[name]
    changed = []
    for key in dict.fromkeys(override_key(o) for o in given):
        if key in ALLOWED_ON_RESUME and OmegaConf.select(cfg, key) != OmegaConf.select(saved, key):
            OmegaConf.update(restored, key, OmegaConf.select(cfg, key))
            changed.append(f"{key}={OmegaConf.select(cfg, key)}")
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
        log = run_dir / "train.log"
        held += ["train.log"] if log.is_file() and log.stat().st_size else []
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
    solved threshold), else ``None``. A run of torchrl-impper 0.2 or earlier has no marker: it is
    finished when its newest checkpoint, one without checksums, is at its frame budget."""
    run_dir = Path(run_dir)
    if (run_dir / FINISHED).is_file():
        return json.loads((run_dir / FINISHED).read_text())
    if not (run_dir / SAVED_CONFIG).is_file() or not (run_dir / "checkpoints").is_dir():
        return None
    budget = OmegaConf.select(OmegaConf.load(run_dir / SAVED_CONFIG), "collector.total_frames")
    steps = {
        int(match.group(1)): path
        for path in (run_dir / "checkpoints").iterdir()
        if (match := re.fullmatch(r"checkpoint-(\d+)", path.name))
    }
    if budget is None or not steps or max(steps) < budget or (steps[max(steps)] / CHECKSUMS).exists():
        return None  # (a run of this version without its marker stopped before its end)
    evaluated = last_logged(run_dir / METRICS, "eval/return")
    return {"status": "done", "frames": max(steps), "eval_return": evaluated[1] if evaluated else math.nan}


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
