"""``impper-train``: the Hydra app over ``configs/`` (also ``python -m torchrl_impper.train``).

Examples::

    impper-train                                     # Imp-PER DDQN on CartPole-v1
    impper-train replay=per seed=3
    impper-train algo=ddpg env=inverted_pendulum replay=impper
    impper-train -m replay=uniform,per,impper seed=0,1,2 hydra/launcher=impper_joblib
    impper-train hydra.run.dir=outputs/my_run resume=true   # under the run's own config

Errors: a problem with the command line or the config (a bad value, an unwritable folder, an
environment that does not fit the algorithm, nothing to resume from, a folder that holds a run
already) is one line on stderr. A single run's config, and every job of a ``-m`` sweep, is
composed and validated before Hydra makes a folder, so a bad value leaves nothing behind (a bad
sweep job is named by its number; the job validates its config again, a cheap check); an error found
while the run is built (an unknown environment) removes what the start wrote. ``resume=true``
continues a run outside Hydra's app (:func:`resume`): it makes no folder and composes nothing new.
Resuming a finished run prints its result and changes nothing. A run stopped by SIGINT or SIGTERM
saves a checkpoint, says where, and exits with the signal's code (``128 + signum``: 130, 143). An
error raised while training prints its full traceback, which also goes to
``<run_dir>/train.log``, and ends with a line naming the frame count and the last good checkpoint.
"""

from __future__ import annotations

import difflib
import itertools
import shutil
import sys
import tempfile
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import cast

import hydra
from hydra import compose, initialize_config_dir
from hydra.conf import HydraConf
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException, MissingConfigException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import ConfigAttributeError, OmegaConfBaseException

from torchrl_impper._console import labelled, set_job_label
from torchrl_impper.config_nodes import CONFIG_DIR
from torchrl_impper.distributed import CollectorWorkerError
from torchrl_impper.trainers.config import register_configs, validate
from torchrl_impper.trainers.resume import (
    RUN_LOG,
    end_line,
    finished_message,
    finished_run,
    held_run_problem,
    is_resume,
    override_key,
    resumed_config,
)

register_configs()
MULTIRUN = ("-m", "--multirun")
RUN_DIR = "hydra.run.dir"  # the key that names a run's folder


RESUME_FROM_CONFIG = (
    "resume=true is read from the command line as typed, with the run folder: impper-train "
    "hydra.run.dir=<run folder> resume=true (a config or a quoted value that sets resume starts no run)"
)


def run(cfg: DictConfig, run_dir: Path) -> dict[str, float]:
    """Validates ``cfg``, trains, and returns the final frame count, greedy return and status
    (``done``, ``solved``, ``stopped``). A new run into a folder that holds one is refused
    (``ValueError``) before anything is written."""
    validate(cfg)
    problem = None if cfg.resume else held_run_problem(run_dir, started=True)
    if problem:
        raise ValueError(problem)
    run_dir.mkdir(parents=True, exist_ok=True)
    probe = run_dir / ".write_test"
    probe.write_text("")
    probe.unlink()
    if not cfg.resume:  # a resumed run keeps the file it started with
        (run_dir / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    from torchrl_impper.trainers.run import Run  # heavy imports after validation

    # building (environments, networks, the replay components) and resuming raise config errors;
    # an error in trainer.train()'s loop is a TrainingError

    trainer = Run(cfg, run_dir)
    try:
        return trainer.train()
    finally:
        trainer.close()


@hydra.main(config_path=CONFIG_DIR, config_name="config", version_base="1.3")
def hydra_app(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    set_job_label(hydra_cfg.job.num if hydra_cfg.mode == RunMode.MULTIRUN else None)
    try:
        return _hydra_job(cfg, hydra_cfg)
    finally:  # joblib's workers run the next job in the same process
        set_job_label(None)


def _hydra_job(cfg: DictConfig, hydra_cfg: HydraConf) -> float:
    run_dir = Path(hydra_cfg.runtime.output_dir)
    fresh = _fresh_run_folder(run_dir)
    named = _named_run_dir(hydra_cfg.overrides.hydra) is not None

    def remove_start() -> None:
        if fresh:
            _remove_start(run_dir, named=named)

    if cfg.resume:  # set by a config, not the command line (main() takes that one)
        remove_start()
        sys.exit(labelled(f"impper-train: error: {RESUME_FROM_CONFIG}"))
    return _train_job(cfg, run_dir, on_refusal=remove_start)


def _train_job(cfg: DictConfig, run_dir: Path, on_refusal: Callable[[], None]) -> float:
    """:func:`run` as a command: its errors as the exit (one line for the command line or the
    config, after ``on_refusal``; the traceback and a line for one raised while training), a stop
    by a signal as ``128 + signum``; returns the greedy return."""
    from torchrl_impper.trainers.run import TrainingError, report

    try:
        result = run(cfg, run_dir)
    except (TrainingError, CollectorWorkerError) as err:  # raised while training: keep the traceback
        traceback.print_exception(err)
        sys.exit(labelled(f"impper-train: error: {err}"))
    except (ValueError, OSError) as err:  # the command line or the config: one line
        on_refusal()
        sys.exit(labelled(f"impper-train: error: {err}"))
    if result["status"] == "stopped":  # its line named the checkpoint; the exit code, the signal
        sys.exit(128 + int(result["signal"]))
    if result["status"] == "done" and not result.get("finished_before"):  # a stop has its own line
        report(run_dir, f"{end_line(result)}; run folder {run_dir}")
    return result["eval_return"]


def output_dir_problem(argv: list[str]) -> str | None:
    """Why the run/sweep folder named on the command line (or the working directory) cannot be
    written, checked before Hydra tries to create it; ``None`` when it can."""
    for folder in _named_folders(argv, RUN_DIR, "hydra.sweep.dir") or ["."]:
        existing = Path(folder).absolute()
        while not existing.exists():
            existing = existing.parent
        try:
            tempfile.TemporaryFile(dir=existing).close()
        except OSError as err:
            return f"output folder {folder!r} is not writable ({existing}: {err.strerror}); pick another"
    return None


def _fresh_run_folder(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds only what Hydra wrote as this run started (``.hydra/`` and an
    empty ``train.log``)."""
    log = run_dir / RUN_LOG
    names = sorted(p.name for p in run_dir.iterdir())
    return names in ([".hydra", RUN_LOG], [".hydra"]) and (not log.exists() or log.stat().st_size == 0)


def _remove_start(run_dir: Path, named: bool) -> None:
    """Removes what a run that failed before training wrote into its fresh folder, and the folder
    itself (and the emptied ``outputs/<date>/`` above it) unless the command line named it."""
    for path in run_dir.iterdir():
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    if not named:
        run_dir.rmdir()
        for parent in run_dir.parents:  # outputs/<date>/, outputs/, when nothing else is in them
            if parent == Path.cwd() or Path.cwd() not in parent.parents or any(parent.iterdir()):
                break
            parent.rmdir()


def compose_job(overrides: Sequence[str], with_hydra: bool = False) -> DictConfig:
    """The job config Hydra composes for ``overrides`` (with the ``hydra`` node if ``with_hydra``)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3", job_name="train"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=with_hydra)


def _named_folders(argv: Sequence[str], *keys: str) -> list[str]:
    """The folders ``argv`` names by ``<key>=<folder>`` for one of ``keys``, in order."""
    return [arg.split("=", 1)[1] for arg in argv if "=" in arg and arg.split("=", 1)[0] in keys]


def _named_run_dir(argv: Sequence[str]) -> Path | None:
    """The run folder ``argv`` names (``hydra.run.dir=``; the last, as Hydra takes it)."""
    named = _named_folders(argv, RUN_DIR)
    return Path(named[-1]) if named else None


def _first_line(err: BaseException) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


def composition_error(err: BaseException) -> str:
    """Hydra's error for a command line that does not compose, as one line with what to type:

    * an option no config group has (``replay=perr``): the group's options, and the nearest;
    * a key the config does not have (``collector.total_frame=3000``): the nearest key of its
      section in the default config (Hydra's own advice, ``+key=value``, adds a key nothing reads);
    * a value of the wrong type (``seed=abc``, ``seed=``): the key and OmegaConf's reason.

    Read from the errors' fields (the missing file and its options; the OmegaConf cause's
    ``full_key``), not from their text; any other error gives its first line."""
    if isinstance(err, MissingConfigException) and err.options and err.missing_cfg_file:
        group, _, value = err.missing_cfg_file.rpartition("/")
        near = difflib.get_close_matches(value, err.options, n=1)
        hint = f"; did you mean {group}={near[0]}?" if near else ""
        return f"{group}={value} is not an option of {group} (one of: {', '.join(err.options)}){hint}"
    cause = err.__cause__
    if isinstance(cause, ConfigAttributeError) and cause.full_key:
        section, _, key = str(cause.full_key).rpartition(".")
        node = compose_job([])
        names = list(OmegaConf.select(node, section) or {}) if section else list(node)
        near = difflib.get_close_matches(key, names, n=1)
        hint = f"did you mean {section + '.' if section else ''}{near[0]}?" if near else "drop it"
        return f"{cause.full_key} is not a key of the config: {hint}"
    if isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None):
        return f"{cause.full_key}: {_first_line(cause)}"
    return _first_line(err)


def check_run(argv: Sequence[str]) -> None:
    """Checks one run's command line (no ``resume=true``: :func:`resume`) before Hydra makes its
    folder: the config composes and validates, and the named folder holds no run. Raises
    ``ValueError`` (one line; :func:`composition_error` for a command line that does not
    compose)."""
    try:
        cfg = compose_job(argv)
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(composition_error(err)) from None
    if cfg.resume:
        raise ValueError(RESUME_FROM_CONFIG)
    run_dir = _named_run_dir(argv)
    problem = held_run_problem(run_dir) if run_dir is not None else None
    if problem:  # before Hydra writes .hydra/ into it
        raise ValueError(problem)
    try:
        validate(cfg)
    except OmegaConfBaseException as err:  # a value left missing (???) or an interpolation to one
        raise ValueError(str(err).splitlines()[0]) from None


def _hydra_argument(arg: str) -> bool:
    return arg.startswith(("hydra.", "hydra/"))


def resume(argv: Sequence[str]) -> None:
    """``impper-train hydra.run.dir=<run folder> resume=true [overrides]``: continues the run in
    that folder under its own config, outside Hydra's app (a resume makes no folder and composes
    no new config): :func:`~torchrl_impper.trainers.resume.resumed_config` says which overrides
    it takes. A finished run is not continued: its result is printed, and nothing changes."""
    if any(arg.startswith("-") for arg in argv):
        sys.exit(
            "impper-train: error: resume=true continues one run, without Hydra's flags "
            "(-m, --config-name, ...): impper-train hydra.run.dir=<run folder> resume=true"
        )
    others = [arg for arg in argv if _hydra_argument(arg) and override_key(arg) != RUN_DIR]
    if others:
        sys.exit(
            f"impper-train: error: resume=true takes the run folder (hydra.run.dir) and no other Hydra "
            f"setting, got {others[0]}: the run keeps the Hydra settings it was started with"
        )
    run_dir = _named_run_dir(argv)
    if run_dir is None:
        sys.exit(
            "impper-train: error: resume=true needs the run folder: "
            "impper-train hydra.run.dir=<run folder> resume=true"
        )
    given = [arg for arg in argv if not _hydra_argument(arg) and override_key(arg) != "resume"]
    try:
        cfg, changed = resumed_config(run_dir, given, compose_job)
    except ValueError as err:
        sys.exit(f"impper-train: error: {err}")
    result = finished_run(run_dir)
    if result is not None:
        print(finished_message(run_dir, result))
        return
    run_dir = run_dir.absolute()  # as Hydra gives a run its folder: the lines name it whole
    from torchrl_impper.trainers.run import report

    try:  # the run's config with today's machine (a logger changed on resume): before any line
        validate(cfg)
    except ValueError as err:
        sys.exit(f"impper-train: error: resume=true: {err}")
    report(
        run_dir,
        f"resume: the run's own config ({run_dir / '.hydra' / 'config.yaml'})"
        + (f", with {', '.join(changed)}" if changed else ""),
    )
    _train_job(cfg, run_dir, on_refusal=lambda: None)


def split_sweep(overrides: Sequence[Override]) -> list[list[str]] | None:
    """The jobs of Hydra's basic sweeper for ``overrides``, in its order: the product of each
    key's values, the keys in the order they first appear (a later override of a key takes its
    place), the last key varying fastest; ``None`` for a sweep it does not take (an interval).
    ``tests/integration/test_checked_before_start.py`` holds it to Hydra's own split."""
    values: dict[str, list[str]] = {}
    for override in overrides:
        key = override.get_key_element()
        if not override.is_sweep_override():
            values[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            values[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            return None
    return [list(job) for job in itertools.product(*values.values())]


def sweep_jobs(argv: Sequence[str]) -> list[list[str]] | None:
    """The overrides of each job of the sweep ``argv`` (``-m ...``), in the order Hydra's basic
    sweeper numbers them (the config's ``hydra.sweeper.params`` first, then the command line's);
    ``None`` where Hydra is left to decide (other Hydra flags, another sweeper, an override that
    does not parse). Raises ``ValueError`` when what every job shares does not compose."""
    overrides = [arg for arg in argv if arg not in MULTIRUN]
    if any(arg.startswith("-") for arg in overrides):
        return None
    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(overrides)
    except (HydraException, OmegaConfBaseException):
        return None
    try:
        shared = compose_job(
            [cast(str, o.input_line) for o in parsed if not o.is_sweep_override()], with_hydra=True
        )
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(composition_error(err)) from None
    if shared.hydra.runtime.choices.get("hydra/sweeper") != "basic":
        return None
    params = [f"{key}={value}" for key, value in (shared.hydra.sweeper.get("params") or {}).items()]
    try:
        return split_sweep(parser.parse_overrides([*params, *overrides]))
    except (HydraException, OmegaConfBaseException):
        return None


def _job_dir(cfg: DictConfig) -> Path:
    """The folder of a sweep's job (``cfg`` with its ``hydra`` node), or ``/nonexistent`` where
    its name needs what only Hydra's launch knows (``hydra.job.override_dirname``, ...)."""
    try:
        return Path(cfg.hydra.sweep.dir) / str(cfg.hydra.sweep.subdir)
    except OmegaConfBaseException:
        return Path("/nonexistent")


def checked_sweep(argv: Sequence[str]) -> None:
    """Composes and validates every job of the sweep ``argv`` before the first one runs, and
    checks that no job's folder holds a run; raises ``ValueError`` (one line) naming the first bad
    job by its number (Hydra's ``hydra.job.num``) and the overrides that make it. A sweep whose jobs
    only Hydra knows (:func:`sweep_jobs` gives ``None``) is left to the jobs' own checks."""
    jobs = sweep_jobs(argv)
    if jobs is None:
        return
    for num, job in enumerate(jobs):
        label = " ".join(o for o in job if not all(o in other for other in jobs)) or " ".join(job)
        try:
            cfg = compose_job(job, with_hydra=True)
            with open_dict(cfg):
                cfg.hydra.job.num = num
            validate(cfg)
            problem = held_run_problem(_job_dir(cfg))
            if problem:
                raise ValueError(problem)
        except (HydraException, OmegaConfBaseException, ValueError) as err:
            reason = _first_line(err) if isinstance(err, ValueError) else composition_error(err)
            raise ValueError(
                f"sweep job {num} of {len(jobs)} ({label}): {reason.rstrip('.')}; no job was started"
            ) from None


def main() -> None:
    argv = sys.argv[1:]
    problem = output_dir_problem(argv)
    if problem:
        sys.exit(f"impper-train: error: {problem}")
    if any(is_resume(arg) for arg in argv):
        resume(argv)
        return
    try:
        if any(arg in MULTIRUN for arg in argv):
            checked_sweep(argv)
        elif not any(arg.startswith("-") for arg in argv):  # Hydra's flags (--help, --cfg): Hydra's job
            check_run(argv)
    except ValueError as err:
        sys.exit(f"impper-train: error: {err}")
    hydra_app()


if __name__ == "__main__":
    main()
