"""Replay schemes: the one route from a scheme's config to its buffer, its schedule and its loss.

A scheme is one file, ``configs/replay/<name>.yaml`` on ``configs/replay/base.yaml``
(:data:`REPLAY_SCHEMES`): ``_target_`` nodes for its storage, sampler, writer, schedule and loss,
which name its classes (nothing here repeats them; docs/method.md's table gives each scheme's
sampling law, weights and cost). Whatever composed the node (the
trainer's Hydra app, or :func:`scheme_config` for :func:`make_replay_buffer` and
:func:`make_schedule`), it reaches its objects here: :func:`buffer_components` (the constructors
a TorchRL buffer calls), :func:`build_schedule` and :func:`build_component` (the loss), each with
``hydra.utils.instantiate``, so a new scheme is one YAML file (and its classes) for every caller,
and nothing below this module reads a config file. Every scheme writes with
:class:`TimestampWriter`, so every stored item carries its timestamp and the clock is
checkpointed the same way whatever the scheme.
"""

from __future__ import annotations

import re
from functools import partial
from pathlib import Path
from typing import Any, cast

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.data import Storage, TensorDictReplayBuffer

from torchrl_impper.config_nodes import CONFIG_DIR
from torchrl_impper.replay.schedule import ReplaySchedule, TDErrorFn

SCHEMES_DIR = Path(CONFIG_DIR) / "replay"
REPLAY_SCHEMES = tuple(sorted(path.stem for path in SCHEMES_DIR.glob("*.yaml") if path.stem != "base"))
# the app-level values scheme nodes interpolate (``${device}``, ``${seed}``), outside the app: the
# constructors' own defaults (no device; seed 0)
_APP_VALUES = {"device": None, "seed": 0}
_READ_DEFAULTS = re.compile(r"_self_|/\w+_node@\w+")  # after base: the constructors' defaults


def scheme_config(scheme: str, **fields: Any) -> DictConfig:
    """``configs/replay/<scheme>.yaml`` on ``base.yaml``, as the trainer composes it, with the shared
    ``fields`` set (``capacity=``, ``alpha=``, ...).

    A scheme's other defaults entries (``/impper_sampler_node@sampler``, ...) add its
    constructors' own defaults, which the constructors apply anyway, so they are not read here.

    Examples:
        >>> scheme_config("oracle", capacity=500).sampler.max_capacity
        500
    """
    if scheme not in REPLAY_SCHEMES:
        raise ValueError(f"replay scheme must be one of {REPLAY_SCHEMES}, got {scheme!r}.")
    loaded = cast(DictConfig, OmegaConf.load(SCHEMES_DIR / f"{scheme}.yaml"))  # a mapping
    defaults = [str(entry) for entry in loaded.pop("defaults")]
    if defaults[:1] != ["base"] or not all(_READ_DEFAULTS.fullmatch(entry) for entry in defaults[1:]):
        raise ValueError(
            f"configs/replay/{scheme}.yaml: defaults {defaults} are not [base, /<component>_node@<component>"
            ", ..., _self_], the entries scheme_config reads"
        )
    base = OmegaConf.load(SCHEMES_DIR / "base.yaml")
    unknown = set(fields) - set(base)
    if unknown:
        raise ValueError(f"{sorted(unknown)} are not fields of configs/replay/base.yaml: {sorted(base)}")
    root = OmegaConf.create({"replay": OmegaConf.merge(base, loaded, fields), **_APP_VALUES})
    return root.replay


def _interpolated(node: DictConfig, name: str) -> bool:
    """Whether ``node`` takes the shared field ``name`` (``key: ${..name}``)."""
    raw = cast("dict[str, Any]", OmegaConf.to_container(node, resolve=False))  # node: a DictConfig
    return f"${{..{name}}}" in raw.values()


def buffer_components(replay: DictConfig, **sampler_options: Any) -> dict[str, Any]:
    """The scheme node ``replay``'s storage, sampler and writer, as the constructors a TorchRL
    buffer calls (each node is ``_partial_``); ``sampler_options`` go to the sampler."""
    return {
        "storage": instantiate(replay.storage),
        "sampler": instantiate(replay.sampler, **sampler_options),
        "writer": instantiate(replay.writer),
    }


class _Named:
    """A partial component (``_partial_: true``): calling it builds the object, and a bad value
    raises a ``ValueError`` that names the config node."""

    def __init__(self, path: str, made: partial) -> None:
        self.path, self.made = path, made

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return self.made(*args, **kwargs)
        except ValueError as err:
            raise ValueError(f"{self.path}: {err}") from err


def build_component(replay: DictConfig, name: str, **options: Any) -> Any:
    """``replay.<name>`` instantiated with ``options`` over the node's values: an object, or
    (``_partial_: true``, e.g. the loss, which the algorithm calls with its TorchRL loss) a
    constructor whose ``ValueError`` names the node."""
    made = instantiate(replay[name], **options)
    return _Named(f"replay.{name}", made) if isinstance(made, partial) else made


def build_schedule(
    replay: DictConfig, replay_buffer: Any, td_error_fn: TDErrorFn, **options: Any
) -> ReplaySchedule:
    """The scheme's per-step schedule, given its buffer and the loss's TD-error function;
    ``options`` go to its class."""
    made = build_component(replay, "schedule", **options)
    return made(replay_buffer, td_error_fn) if isinstance(made, _Named) else made


def make_replay_buffer(
    scheme: str,
    capacity: int,
    *,
    batch_size: int,
    alpha: float | None = None,
    beta: float | None = None,
    eps: float | None = None,
    storage: Storage | None = None,
    generator: torch.Generator | None = None,
    buffer_class: type[TensorDictReplayBuffer] = TensorDictReplayBuffer,
    buffer_options: dict[str, Any] | None = None,
    **sampler_options: Any,
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` for the scheme ``scheme``; ``sampler_options`` go to its sampler
    (e.g. :class:`ImpPERSampler`'s ``num_fragments``).

    ``alpha`` and ``beta`` default to ``configs/replay/base.yaml``'s (0.6, 0.4) and reach the
    prioritized samplers; ``eps=None`` keeps the sampler's own default (TorchRL's ``1e-8``; the
    trainer passes the config's ``replay.eps``). A value the scheme's sampler does not take
    (``eps`` for uniform replay, ``alpha`` for LaBER) raises ``ValueError``.

    Storage, sampler and writer are handed to ``buffer_class`` as constructors, which TorchRL's
    buffers call; ``buffer_options`` go to ``buffer_class`` too. With
    ``buffer_options={"service_backend": "ray", ...}`` the components are built inside a Ray
    actor (:mod:`torchrl_impper.distributed.replay`).

    Examples:
        >>> rb = make_replay_buffer("impper", 1000, batch_size=32, num_fragments=8)
        >>> type(rb.sampler).__name__, type(rb.writer).__name__
        ('ImpPERSampler', 'TimestampWriter')
    """
    given = {
        name: value for name, value in (("alpha", alpha), ("beta", beta), ("eps", eps)) if value is not None
    }
    replay = scheme_config(scheme, capacity=capacity, batch_size=batch_size, **given)
    sampler = replay.sampler
    for name in given:
        if not _interpolated(sampler, name):
            raise ValueError(f"replay scheme {scheme!r}: its sampler ({sampler._target_}) takes no {name}")
    if eps is None and "eps" in sampler:
        del sampler["eps"]  # the sampler's own default
    components = buffer_components(replay, **sampler_options)
    if storage is not None:
        components["storage"] = storage
    return buffer_class(
        **components,
        batch_size=batch_size,
        generator=generator,
        **(buffer_options or {}),
    )


def make_schedule(
    scheme: str, replay_buffer: TensorDictReplayBuffer, td_error_fn: TDErrorFn, **options: Any
) -> ReplaySchedule:
    """The per-step schedule of the scheme ``scheme``, given the buffer and the TD-error function;
    ``options`` go to its class (``impper``: ``refit_every``, ``predict_every``; ``oracle``:
    ``refresh_every``; ...), the rest are ``configs/replay/base.yaml``'s. Uniform replay and PER
    get the no-op :class:`ReplaySchedule`, which takes no options.

    Examples:
        >>> rb = make_replay_buffer("oracle", 100, batch_size=8)
        >>> type(make_schedule("oracle", rb, lambda batch: batch["td_error"], refresh_every=5)).__name__
        'RealPrioritySchedule'
    """
    return build_schedule(scheme_config(scheme), replay_buffer, td_error_fn, **options)
