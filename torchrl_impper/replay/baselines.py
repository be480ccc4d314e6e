"""The four replay schemes the paper compares, built on one interface.

=========  ==========================  =========================  ==============================
kind       sampler                     schedule                   loss correction
=========  ==========================  =========================  ==============================
uniform    ``RandomSampler``           none                       ``"none"`` (Vanilla-ER)
per        ``PrioritizedSampler``      none                       ``"per"`` (Org-PER)
oracle     ``PrioritizedSampler``      refresh all every R steps  ``"per"`` (real-priority PER)
impper     ``ImpPERSampler``           refit K / predict D        ``"impper"``
=========  ==========================  =========================  ==============================

Every kind writes with :class:`TimestampWriter`, so every stored item carries its timestamp
and the clock is checkpointed the same way whatever the scheme.
"""

from __future__ import annotations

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

from torchrl_impper.replay.sampler import ImpPERSampler
from torchrl_impper.replay.schedule import (
    ImpPERSchedule,
    RealPrioritySchedule,
    ReplaySchedule,
    TDErrorFn,
)
from torchrl_impper.replay.writer import TimestampWriter

REPLAY_KINDS = ("uniform", "per", "oracle", "impper")
CORRECTIONS = {"uniform": "none", "per": "per", "oracle": "per", "impper": "impper"}


def _check_kind(kind: str) -> None:
    if kind not in REPLAY_KINDS:
        raise ValueError(f"replay kind must be one of {REPLAY_KINDS}, got {kind!r}.")


def make_replay_buffer(
    kind: str,
    capacity: int,
    *,
    batch_size: int,
    alpha: float = 0.6,
    beta: float = 0.4,
    eps: float = 1e-8,
    storage: Storage | None = None,
    generator: torch.Generator | None = None,
    buffer_class: type[TensorDictReplayBuffer] = TensorDictReplayBuffer,
    buffer_options: dict[str, Any] | None = None,
    **impper_options: Any,
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` for ``kind``; ``impper_options`` go to :class:`ImpPERSampler`.

    Storage, sampler and writer are handed to ``buffer_class`` as constructors, which TorchRL's
    buffers call; ``buffer_options`` go to ``buffer_class`` too. With
    ``buffer_options={"service_backend": "ray", ...}`` the components are built inside a Ray
    actor (:mod:`torchrl_impper.distributed.replay`).

    Examples:
        >>> rb = make_replay_buffer("impper", 1000, batch_size=32, num_fragments=8)
        >>> type(rb.sampler).__name__, type(rb.writer).__name__
        ('ImpPERSampler', 'TimestampWriter')
    """
    _check_kind(kind)
    if kind == "uniform":
        sampler = RandomSampler
    elif kind == "impper":
        sampler = partial(ImpPERSampler, capacity, alpha, beta, eps, **impper_options)
    else:
        sampler = partial(PrioritizedSampler, capacity, alpha, beta, eps)
    return buffer_class(
        storage=storage if storage is not None else partial(LazyTensorStorage, capacity),
        sampler=sampler,
        writer=TimestampWriter,
        batch_size=batch_size,
        generator=generator,
        **(buffer_options or {}),
    )


def make_schedule(
    kind: str,
    replay_buffer: TensorDictReplayBuffer,
    td_error_fn: TDErrorFn,
    *,
    refit_every: int,
    predict_every: int,
    refresh_every: int,
    sweep_batch_size: int = 1024,
    device: torch.device | str | None = None,
) -> ReplaySchedule:
    """The per-step schedule for ``kind`` (a no-op for uniform replay and PER)."""
    _check_kind(kind)
    sweep = {"sweep_batch_size": sweep_batch_size, "device": device}
    if kind == "impper":
        return ImpPERSchedule(
            replay_buffer,
            td_error_fn,
            refit_every=refit_every,
            predict_every=predict_every,
            **sweep,
        )
    if kind == "oracle":
        return RealPrioritySchedule(replay_buffer, td_error_fn, refresh_every=refresh_every, **sweep)
    return ReplaySchedule()
