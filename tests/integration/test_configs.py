"""Every config composes, validates, and feeds constructors whose arguments it matches."""

from __future__ import annotations

import inspect

import pytest
from omegaconf import OmegaConf

from tests.integration.helpers import CONFIGS, compose_config
from torchrl_impper import ImpPERSampler
from torchrl_impper.trainers.config import validate
from torchrl_impper.trainers.loop import IMPPER_OPTIONS

GROUPS = {
    group.name: sorted(p.stem for p in group.glob("*.yaml")) for group in CONFIGS.iterdir() if group.is_dir()
}


def algo_for(env: str) -> str:
    return "ddpg" if OmegaConf.load(CONFIGS / "env" / f"{env}.yaml").kind == "mujoco" else "dqn"


@pytest.mark.parametrize(
    "overrides",
    [
        [f"{group}={option}"]
        for group, options in GROUPS.items()
        for option in options
        if group not in ("env",)
    ]
    + [[f"env={env}", f"algo={algo_for(env)}"] for env in GROUPS["env"]],
    ids=lambda o: ",".join(o),
)
def test_every_config_composes_and_validates(overrides):
    if overrides[0].startswith("experiment=paper_mujoco"):
        overrides = [*overrides, "env=hopper"]
    cfg = compose_config(*overrides)
    validate(cfg)
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)


def test_walks_every_group():
    assert {"algo", "env", "replay", "logger", "experiment", "debug"} <= set(GROUPS)
    assert len(GROUPS["env"]) >= 19


def test_every_replay_field_feeds_a_constructor():
    from dataclasses import fields

    from torchrl_impper import ImpPERLoss, make_replay_buffer, make_schedule
    from torchrl_impper.trainers.config import ReplayConfig

    # the buffer factory's first argument; the beta scheduler; the trainer's choice of buffer class
    consumed = {"kind", "beta_end", "backend"}
    for constructor in (ImpPERSampler.__init__, make_replay_buffer, make_schedule, ImpPERLoss.__init__):
        consumed |= set(inspect.signature(constructor).parameters)
    assert {f.name for f in fields(ReplayConfig)} <= consumed
    assert set(IMPPER_OPTIONS) <= set(inspect.signature(ImpPERSampler.__init__).parameters)


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("replay.alpha=-1", "replay.alpha=-1"),
        ("replay.rho_sum=1.0", "replay.rho_sum=1.0"),
        ("replay.refit_every=0", "replay.refit_every=0"),
        ("replay.tau_min=-1", "replay.tau_min=-1"),
        ("replay.kind=prio", "replay.kind='prio'"),
        ("algo.gamma=1.5", "algo.gamma=1.5"),
    ],
)
def test_bad_values_fail_validation(override, match):
    with pytest.raises(ValueError, match=match):
        validate(compose_config(override))


@pytest.mark.parametrize(
    ("preset", "launcher"),
    [
        ("impper_joblib", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"),
        ("impper_slurm", "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"),
        ("impper_ray", "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"),
    ],
)
def test_launcher_presets_compose_onto_their_plugins(preset, launcher):
    from hydra import compose, initialize_config_dir

    from torchrl_impper.train import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"hydra/launcher={preset}"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_ == launcher
    if preset == "impper_slurm":  # the plugin's schema underneath: its fields are all there
        assert cfg.hydra.launcher.partition is None and cfg.hydra.launcher.cpus_per_task == 4


def test_type_errors_fail_at_compose():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        compose_config("seed=abc")
    with pytest.raises(ConfigCompositionException):
        compose_config("replay.alhpa=0.5")
