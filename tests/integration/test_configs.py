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

    consumed = {"kind", "beta_end"}  # the buffer factory's first argument; the beta scheduler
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


def test_type_errors_fail_at_compose():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        compose_config("seed=abc")
    with pytest.raises(ConfigCompositionException):
        compose_config("replay.alhpa=0.5")
