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
``sampler``             ``per_rank``         :class:`~torchrl_impper.RankBasedSampler`
``sampler``             ``impper_rank``      :class:`~torchrl_impper.RankImpPERSampler`
``writer``              ``timestamp``        :class:`~torchrl_impper.TimestampWriter`
``loss``                ``impper``           :class:`.ImpPERTrainerLoss` around a loss config
``target_net_updater``  ``impper_hard``      ``HardUpdate`` on the loss inside the wrapper
``target_net_updater``  ``impper_soft``      ``SoftUpdate`` on the loss inside the wrapper
``hook``                ``impper_schedule``  :class:`.ImpPERScheduleHook`
======================  ===================  ===============================================

Each dataclass is derived from its constructor's signature (:func:`torchrl_impper.config_nodes.builds`):
the constructor owns every default, and a new argument reaches the config without an edit here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from torchrl.objectives import HardUpdate, LossModule, SoftUpdate
from torchrl.trainers.algorithms.configs.data import RoundRobinWriterConfig, SamplerConfig
from torchrl.trainers.algorithms.configs.hooks import HookConfig
from torchrl.trainers.algorithms.configs.objectives import (
    HardUpdateConfig,
    LossConfig,
    SoftUpdateConfig,
)

from torchrl_impper.config_nodes import arguments, builds, builds_fields
from torchrl_impper.integrations.hooks import ImpPERScheduleHook
from torchrl_impper.integrations.loss import ImpPERTrainerLoss
from torchrl_impper.objectives import ImpPERLoss
from torchrl_impper.replay import (
    ImpPERSampler,
    ImpPERSchedule,
    RankBasedSampler,
    RankImpPERSampler,
    TimestampWriter,
)

ImpPERSamplerConfig = builds(
    ImpPERSampler,
    exclude=("dtype",),
    bases=(SamplerConfig,),
    target_path="torchrl_impper.ImpPERSampler",
    doc="Hydra configuration for :class:`~torchrl_impper.ImpPERSampler` (all but ``dtype``).",
)

RankBasedSamplerConfig = builds(
    RankBasedSampler,
    bases=(SamplerConfig,),
    target_path="torchrl_impper.RankBasedSampler",
    doc="Hydra configuration for :class:`~torchrl_impper.RankBasedSampler` (rank-based PER).",
)

RankImpPERSamplerConfig = builds(
    RankImpPERSampler,
    bases=(SamplerConfig,),
    target_path="torchrl_impper.RankImpPERSampler",
    doc="Hydra configuration for :class:`~torchrl_impper.RankImpPERSampler` (with "
    "``loss.correction=impper_rank`` and the ``impper_schedule`` hook).",
)

TimestampWriterConfig = builds(
    TimestampWriter,
    bases=(RoundRobinWriterConfig,),
    target_path="torchrl_impper.TimestampWriter",
    doc="Hydra configuration for :class:`~torchrl_impper.TimestampWriter`.",
)

# ImpPERLoss's keyword arguments (after loss_module): what make_impper_loss hands it
LOSS_OPTIONS = tuple(arguments(ImpPERLoss, skip=1))


def make_impper_loss(loss_module: LossModule | Any, **kwargs: Any) -> ImpPERTrainerLoss:
    """Builds the inner loss (a loss, or a partial given the trainer's networks) and wraps it.

    ``kwargs`` are :class:`~torchrl_impper.ImpPERLoss`'s options (:data:`LOSS_OPTIONS`) and the
    networks a trainer calls a partial loss with, some of them ``None`` (``SACTrainer``:
    ``actor_network=..., critic_network=...``); only those given reach an inner partial. An inner
    loss that is already built keeps its own networks, as TorchRL's trainers leave a built loss
    alone.
    """
    options = {name: kwargs.pop(name) for name in LOSS_OPTIONS if name in kwargs}
    if not isinstance(loss_module, LossModule):
        loss_module = loss_module(**{name: net for name, net in kwargs.items() if net is not None})
    return ImpPERTrainerLoss(loss_module, **options)


ImpPERLossConfig = builds(
    ImpPERLoss,
    bases=(LossConfig,),
    extra=(("_partial_", Any, field(default="${.loss_module._partial_}")),),
    target_path="torchrl_impper.integrations.configs.make_impper_loss",
    name="ImpPERLossConfig",
    doc="""Hydra configuration for :class:`~torchrl_impper.integrations.ImpPERTrainerLoss`.

``loss_module`` is a TorchRL loss config (``DQNLossConfig``, ``SACLossConfig``, ...), or an
interpolation of the user's own loss node (``loss_module: ${loss}``). The wrapper is a
partial exactly when that inner config is, so a trainer that hands the networks to a partial
loss (``DQNTrainer`` calls ``loss_module(value_network=...)``) reaches the inner loss.
""",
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


# the schedule's options (after the buffer and the TD-error function, the trainer's), then the hook's
ImpPERScheduleHookConfig = builds(
    ImpPERSchedule,
    skip=2,
    bases=(HookConfig,),
    extra=tuple(builds_fields(ImpPERScheduleHook, skip=2)),
    target_path="torchrl_impper.integrations.ImpPERScheduleHook",
    name="ImpPERScheduleHookConfig",
    doc="""Hydra configuration for :class:`.ImpPERScheduleHook`.

The replay buffer and the TD-error function are the trainer's (taken at registration), so
the config holds the schedule's options and the hook's own.
""",
)


CONFIGS = (
    ("sampler", "impper", ImpPERSamplerConfig),
    ("sampler", "per_rank", RankBasedSamplerConfig),
    ("sampler", "impper_rank", RankImpPERSamplerConfig),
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
        >>> sorted(ConfigStore.instance().list("sampler"))[:5]
        ['consuming.yaml', 'impper.yaml', 'impper_rank.yaml', 'per_rank.yaml', 'prioritized.yaml']
    """
    config_store = ConfigStore.instance() if config_store is None else config_store
    for group, name, node in CONFIGS:
        config_store.store(group=group, name=name, node=node)
