"""The replay schemes compared, for code that builds them without Hydra.

=========  ==========================  =========================  ==============================
scheme     sampler                     schedule                   loss correction
=========  ==========================  =========================  ==============================
uniform    ``RandomSampler``           none                       ``"none"`` (Vanilla-ER)
per        ``PrioritizedSampler``      none                       ``"per"`` (Org-PER)
oracle     ``PrioritizedSampler``      refresh all every R steps  ``"per"`` (real-priority PER)
impper     ``ImpPERSampler``           refit K / predict D        ``"impper"``
impper_sn  ``ImpPERSampler``           none                       ``"impper_sn"`` (self-normalised)
laber      ``LaBERSampler``            gives it ``td_error``      ``"per"`` (LaBER-mean weights)
=========  ==========================  =========================  ==============================

Every scheme writes with :class:`TimestampWriter`, so every stored item carries its timestamp
and the clock is checkpointed the same way whatever the scheme.

The table is :data:`REPLAY_SCHEMES`; :func:`make_replay_buffer` and :func:`make_schedule` read it
and nothing else. The trainer does not use this module: it builds each scheme from its
``configs/replay/<name>.yaml`` (``_target_`` nodes naming the same classes;
``tests/integration/test_configs.py`` checks that the two agree). A new scheme for the trainer is
one YAML file and its class; a row here only makes it reachable by name from Python too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
from torchrl.data import (
    LazyTensorStorage,
    PrioritizedSampler,
    RandomSampler,
    Storage,
    TensorDictReplayBuffer,
)
from torchrl.data.replay_buffers.samplers import Sampler

from torchrl_impper.replay.laber import LaBERSampler, LaBERSchedule
from torchrl_impper.replay.sampler import ImpPERSampler
from torchrl_impper.replay.schedule import (
    ImpPERSchedule,
    RealPrioritySchedule,
    ReplaySchedule,
    TDErrorFn,
)
from torchrl_impper.replay.writer import TimestampWriter


def _no_schedule(replay_buffer: TensorDictReplayBuffer, td_error_fn: TDErrorFn) -> ReplaySchedule:
    """Uniform replay and PER keep nothing between steps."""
    return ReplaySchedule()


@dataclass(frozen=True)
class ReplayScheme:
    """What one scheme is made of.

    Attributes:
        sampler: the sampler class; a prioritized one is built as
            ``sampler(capacity, alpha=, beta=, eps=, **options)``, another as ``sampler(**options)``.
        prioritized: whether the sampler takes PER's ``max_capacity, alpha, beta, eps``.
        schedule: called as ``schedule(replay_buffer, td_error_fn, **options)``.
        correction: the ``ImpPERLoss`` correction that matches the sampler.
    """

    sampler: type[Sampler]
    prioritized: bool
    schedule: Callable[..., ReplaySchedule]
    correction: str


REPLAY_SCHEMES = {
    "uniform": ReplayScheme(RandomSampler, False, _no_schedule, "none"),
    "per": ReplayScheme(PrioritizedSampler, True, _no_schedule, "per"),
    "oracle": ReplayScheme(PrioritizedSampler, True, RealPrioritySchedule, "per"),
    "impper": ReplayScheme(ImpPERSampler, True, ImpPERSchedule, "impper"),
    "impper_sn": ReplayScheme(ImpPERSampler, True, _no_schedule, "impper_sn"),
    "laber": ReplayScheme(LaBERSampler, False, LaBERSchedule, "per"),
}
REPLAY_KINDS = tuple(REPLAY_SCHEMES)
CORRECTIONS = {kind: scheme.correction for kind, scheme in REPLAY_SCHEMES.items()}


def _scheme(kind: str) -> ReplayScheme:
    scheme = REPLAY_SCHEMES.get(kind)
    if scheme is None:
        raise ValueError(f"replay kind must be one of {REPLAY_KINDS}, got {kind!r}.")
    return scheme


def make_replay_buffer(
    kind: str,
    capacity: int,
    *,
    batch_size: int,
    alpha: float = 0.6,
    beta: float = 0.4,
    eps: float | None = None,
    storage: Storage | None = None,
    generator: torch.Generator | None = None,
    buffer_class: type[TensorDictReplayBuffer] = TensorDictReplayBuffer,
    buffer_options: dict[str, Any] | None = None,
    **sampler_options: Any,
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` for ``kind``; ``sampler_options`` go to its sampler (e.g.
    :class:`ImpPERSampler`'s ``num_fragments``).

    ``eps=None`` keeps the sampler's own default (TorchRL's ``1e-8``); the trainer passes the
    config's ``replay.eps`` (``configs/replay/base.yaml``). ``alpha`` and ``beta`` apply to the
    prioritized schemes only; ``eps`` to those and to ``laber``.

    Storage, sampler and writer are handed to ``buffer_class`` as constructors, which TorchRL's
    buffers call; ``buffer_options`` go to ``buffer_class`` too. With
    ``buffer_options={"service_backend": "ray", ...}`` the components are built inside a Ray
    actor (:mod:`torchrl_impper.distributed.replay`).

    Examples:
        >>> rb = make_replay_buffer("impper", 1000, batch_size=32, num_fragments=8)
        >>> type(rb.sampler).__name__, type(rb.writer).__name__
        ('ImpPERSampler', 'TimestampWriter')
    """
    scheme = _scheme(kind)
    if scheme.prioritized:
        eps_option = {} if eps is None else {"eps": eps}
        sampler_options = {
            "max_capacity": capacity,
            "alpha": alpha,
            "beta": beta,
            **eps_option,
            **sampler_options,
        }
    elif eps is not None:  # LaBER's offset; uniform replay has none and refuses it
        sampler_options = {"eps": eps, **sampler_options}
    return buffer_class(
        storage=storage if storage is not None else partial(LazyTensorStorage, capacity),
        sampler=partial(scheme.sampler, **sampler_options),
        writer=TimestampWriter,
        batch_size=batch_size,
        generator=generator,
        **(buffer_options or {}),
    )


def make_schedule(
    kind: str, replay_buffer: TensorDictReplayBuffer, td_error_fn: TDErrorFn, **options: Any
) -> ReplaySchedule:
    """The per-step schedule for ``kind``; ``options`` go to its class (``impper``:
    ``refit_every``, ``predict_every``; ``oracle``: ``refresh_every``; both: ``sweep_batch_size``,
    ``device``). Uniform replay and PER get the no-op :class:`ReplaySchedule` and take no options.

    Examples:
        >>> rb = make_replay_buffer("oracle", 100, batch_size=8)
        >>> type(make_schedule("oracle", rb, lambda batch: batch["td_error"], refresh_every=5)).__name__
        'RealPrioritySchedule'
    """
    return _scheme(kind).schedule(replay_buffer, td_error_fn, **options)
