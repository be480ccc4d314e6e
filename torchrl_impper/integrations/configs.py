"""Hydra ``_target_`` configs for Imp-PER, registered beside TorchRL's own.

TorchRL 0.14.1 stores one dataclass per component in Hydra's ConfigStore
(``torchrl/trainers/algorithms/configs/__init__.py``, ``_register_configs``) under flat groups
(``sampler``, ``writer``, ``loss``, ``target_net_updater``, ``hook``, ...), and a user's config
picks them in its defaults list, e.g. ``sampler@replay_buffer.sampler: prioritized``.
:func:`register_impper_configs` adds, in the same groups:

======================  ===================  ===============================================
group                   name                 builds
======================  ===================  ===============================================
``sampler``             ``impper``           :class:`~torchrl_impper.ImpPERSampler`
``writer``              ``timestamp``        :class:`~torchrl_impper.TimestampWriter`
``loss``                ``impper``           :class:`.ImpPERTrainerLoss` around a loss config
``target_net_updater``  ``impper_hard``      ``HardUpdate`` on the loss inside the wrapper
``target_net_updater``  ``impper_soft``      ``SoftUpdate`` on the loss inside the wrapper
``hook``                ``impper_schedule``  :class:`.ImpPERScheduleHook`
======================  ===================  ===============================================

The fields mirror the constructors (``tests/integration/test_torchrl_trainers.py`` checks it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING
from torchrl.objectives import HardUpdate, LossModule, SoftUpdate
from torchrl.trainers.algorithms.configs.data import RoundRobinWriterConfig, SamplerConfig
from torchrl.trainers.algorithms.configs.hooks import HookConfig
from torchrl.trainers.algorithms.configs.objectives import (
    HardUpdateConfig,
    LossConfig,
    SoftUpdateConfig,
)

from torchrl_impper.integrations.loss import ImpPERTrainerLoss
from torchrl_impper.objectives import ImpPERLoss


@dataclass
class ImpPERSamplerConfig(SamplerConfig):
    """Hydra configuration for :class:`~torchrl_impper.ImpPERSampler` (every argument but ``dtype``)."""

    max_capacity: int = MISSING
    alpha: float = MISSING
    beta: float = MISSING
    eps: float = 1e-8
    num_fragments: int = 16  # M, rows per sweep (eq. 9)
    rho_sum: float = 0.3  # rho_1 of eq. 10 (paper)
    rho_min: float = 0.3  # rho_2 of eq. 10 (paper)
    feature: str = "timestamp"  # or "age"
    stamp: str = "last_write"  # or "insertion"
    history: int = 4  # sweeps of rows the sum model keeps
    reduction: str = "max"
    max_priority_within_buffer: bool = False
    _target_: str = "torchrl_impper.ImpPERSampler"


@dataclass
class TimestampWriterConfig(RoundRobinWriterConfig):
    """Hydra configuration for :class:`~torchrl_impper.TimestampWriter`."""

    timestamp_key: str = "timestamp"
    _target_: str = "torchrl_impper.TimestampWriter"


@dataclass
class ImpPERLossConfig(LossConfig):
    """Hydra configuration for :class:`~torchrl_impper.integrations.ImpPERTrainerLoss`.

    ``loss_module`` is a TorchRL loss config (``DQNLossConfig``, ``SACLossConfig``, ...), or an
    interpolation of the user's own loss node (``loss_module: ${loss}``). The wrapper is a
    partial exactly when that inner config is, so a trainer that hands the networks to a partial
    loss (``DQNTrainer`` calls ``loss_module(value_network=...)``) reaches the inner loss.
    """

    loss_module: Any = MISSING
    correction: str = "impper"  # or "impper_sn", "per", "none"
    tau_min: float = 0.0  # lower truncation of w (paper: 0)
    tau_max: float | None = None  # upper truncation of w; None is sqrt(batch size) (paper)
    weight_actor: bool = False  # DDPG: also weight loss_actor
    _partial_: Any = "${.loss_module._partial_}"
    _target_: str = "torchrl_impper.integrations.configs.make_impper_loss"


def make_impper_loss(
    loss_module: LossModule | Any,
    *,
    correction: str = "impper",
    tau_min: float = 0.0,
    tau_max: float | None = None,
    weight_actor: bool = False,
    **networks: Any,
) -> ImpPERTrainerLoss:
    """Builds the inner loss (a loss, or a partial given the trainer's ``networks``) and wraps it.

    A trainer calls a partial loss with its networks, some of them ``None``
    (``SACTrainer``: ``actor_network=..., critic_network=...``); only those given reach an inner
    partial. An inner loss that is already built keeps its own networks, as TorchRL's trainers
    leave a built loss alone.
    """
    if not isinstance(loss_module, LossModule):
        loss_module = loss_module(**{name: net for name, net in networks.items() if net is not None})
    return ImpPERTrainerLoss(
        loss_module,
        correction=correction,
        tau_min=tau_min,
        tau_max=tau_max,
        weight_actor=weight_actor,
    )


def _inner_loss(loss_module: LossModule) -> LossModule:
    """The loss holding the target parameters: the wrapped one for Imp-PER's wrapper."""
    return loss_module.loss_module if isinstance(loss_module, ImpPERLoss) else loss_module


def make_hard_update(loss_module: LossModule, **kwargs: Any) -> HardUpdate:
    """TorchRL's ``HardUpdate`` on the loss that owns the target networks."""
    return HardUpdate(_inner_loss(loss_module), **kwargs)


def make_soft_update(loss_module: LossModule, **kwargs: Any) -> SoftUpdate:
    """TorchRL's ``SoftUpdate`` on the loss that owns the target networks."""
    return SoftUpdate(_inner_loss(loss_module), **kwargs)


@dataclass
class ImpPERHardUpdateConfig(HardUpdateConfig):
    """``HardUpdateConfig`` for a trainer whose loss is Imp-PER's wrapper."""

    _target_: str = "torchrl_impper.integrations.configs.make_hard_update"


@dataclass
class ImpPERSoftUpdateConfig(SoftUpdateConfig):
    """``SoftUpdateConfig`` for a trainer whose loss is Imp-PER's wrapper."""

    _target_: str = "torchrl_impper.integrations.configs.make_soft_update"


@dataclass
class ImpPERScheduleHookConfig(HookConfig):
    """Hydra configuration for :class:`~torchrl_impper.integrations.ImpPERScheduleHook`.

    The replay buffer and the TD-error function are the trainer's (taken at registration), so
    the config holds the schedule only.
    """

    refit_every: int = MISSING  # K, optimisation steps between sweeps (paper: 1e4-1e5)
    predict_every: int = MISSING  # D, optimisation steps between predictions (paper: 1e4)
    sweep_batch_size: int = 1024  # items per forward pass of a sweep
    device: Any = None  # where a sweep's batches go (the network's device)
    sweep_fraction: float = 1.0  # f in (0, 1]: share of each fragment a sweep evaluates (1: all)
    sweep_seed: int = 0  # seeds the sub-sampled sweeps' subsets (checkpointed)
    log_diagnostics: bool = True  # sweep diagnostics into the trainer's log, as "impper/<name>"
    _target_: str = "torchrl_impper.integrations.ImpPERScheduleHook"


CONFIGS = (
    ("sampler", "impper", ImpPERSamplerConfig),
    ("writer", "timestamp", TimestampWriterConfig),
    ("loss", "impper", ImpPERLossConfig),
    ("target_net_updater", "impper_hard", ImpPERHardUpdateConfig),
    ("target_net_updater", "impper_soft", ImpPERSoftUpdateConfig),
    ("hook", "impper_schedule", ImpPERScheduleHookConfig),
)


def register_impper_configs(config_store: ConfigStore | None = None) -> None:
    """Stores the Imp-PER configs in Hydra's ConfigStore, in TorchRL's groups (:data:`CONFIGS`).

    Importing this module has already registered TorchRL's own configs (its config package
    registers them on import). Calling this again stores the same nodes again (idempotent).

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_impper_configs()
        >>> sorted(ConfigStore.instance().list("sampler"))[:3]
        ['consuming.yaml', 'impper.yaml', 'prioritized.yaml']
    """
    config_store = ConfigStore.instance() if config_store is None else config_store
    for group, name, node in CONFIGS:
        config_store.store(group=group, name=name, node=node)
