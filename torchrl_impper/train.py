"""``impper-train``: the Hydra app over ``configs/`` (also ``python -m torchrl_impper.train``).

Examples::

    impper-train                                     # Imp-PER DDQN on CartPole-v1
    impper-train replay=per seed=3
    impper-train algo=ddpg env=inverted_pendulum replay=impper
    impper-train -m replay=uniform,per,impper seed=0,1,2 hydra/launcher=impper_joblib
    impper-train hydra.run.dir=outputs/my_run resume=true

Errors: a problem with the command line or the config (a bad value, an unwritable folder, an
environment that does not fit the algorithm, nothing to resume from) is one line on stderr. An
error raised while training prints its full traceback, which also goes to
``<run_dir>/train.log``, and ends with a line naming the frame count and the last good checkpoint.
"""

from __future__ import annotations

import sys
import tempfile
import traceback
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_impper.distributed import CollectorWorkerError
from torchrl_impper.trainers.config import register_configs, validate


def _config_dir() -> str:
    """``configs/`` as installed inside the package (a wheel: ``torchrl_impper/configs``, setup.py),
    else the repository's top-level ``configs/`` beside the package (a checkout, ``pip install -e``)."""
    package = Path(__file__).resolve().parent
    installed = package / "configs"
    return str(installed if (installed / "config.yaml").is_file() else package.parent / "configs")


CONFIG_DIR = _config_dir()

register_configs()


def run(cfg: DictConfig, run_dir: Path) -> dict[str, float]:
    """Validates ``cfg``, trains, and returns the final frame count and greedy return."""
    validate(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    probe = run_dir / ".write_test"
    probe.write_text("")
    probe.unlink()
    (run_dir / "config_resolved.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    from torchrl_impper.trainers.loop import OffPolicyTrainer  # heavy imports after validation

    # building (environments, networks, the replay components) and resuming raise config errors;
    # an error in trainer.train()'s loop is a TrainingError

    trainer = OffPolicyTrainer(cfg, run_dir)
    try:
        return trainer.train()
    finally:
        trainer.close()


@hydra.main(config_path=CONFIG_DIR, config_name="config", version_base="1.3")
def hydra_app(cfg: DictConfig) -> float:
    from torchrl_impper.trainers.loop import TrainingError

    try:
        result = run(cfg, Path(HydraConfig.get().runtime.output_dir))
    except (TrainingError, CollectorWorkerError) as err:  # raised while training: keep the traceback
        traceback.print_exception(err)
        sys.exit(f"impper-train: error: {err}")
    except (ValueError, OSError) as err:  # the command line or the config: one line
        sys.exit(f"impper-train: error: {err}")
    print(f"done: {result['frames']} frames, greedy return {result['eval_return']:.1f}")
    return result["eval_return"]


def output_dir_problem(argv: list[str]) -> str | None:
    """Why the run/sweep folder named on the command line (or the working directory) cannot be
    written, checked before Hydra tries to create it; ``None`` when it can."""
    dirs = [arg.split("=", 1)[1] for arg in argv if arg.startswith(("hydra.run.dir=", "hydra.sweep.dir="))]
    for folder in dirs or ["."]:
        existing = Path(folder).absolute()
        while not existing.exists():
            existing = existing.parent
        try:
            tempfile.TemporaryFile(dir=existing).close()
        except OSError as err:
            return f"output folder {folder!r} is not writable ({existing}: {err.strerror}); pick another"
    return None


def main() -> None:
    problem = output_dir_problem(sys.argv[1:])
    if problem:
        sys.exit(f"impper-train: error: {problem}")
    hydra_app()


if __name__ == "__main__":
    main()
