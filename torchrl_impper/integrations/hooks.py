"""Imp-PER's per-step schedule as a TorchRL trainer hook.

Where it runs. ``Trainer.optim_steps`` (``torchrl/trainers/trainers.py``) runs, for each
optimisation step: ``process_optim_batch`` ops (the algorithm trainers' ``ReplayBufferTrainer``
samples here), the loss, ``post_loss`` ops (the trainers' priority update,
``rb.update_tensordict_priority``), ``process_loss``, ``optimizer``, ``post_optim`` ops (the
target-network update). The paper's order is *schedule, then sample* (Algorithm 1: the sweep and
the prediction precede the draw that uses them), so the hook is a ``process_optim_batch`` op put
**ahead of** the trainer's sampling op. ``register_op`` only appends, and the algorithm trainers
register their sampling op in ``__init__``, before any hook from a config, so
:meth:`ImpPERScheduleHook.register` moves its op to the front of that list.

The alternatives were measured against that order: ``pre_optim_steps`` runs once per *collected
batch*, not per optimisation step, so with ``optim_steps_per_batch > 1`` K and D would count
batches; ``post_optim`` runs after the step, so a sweep there precedes the next collection's
``extend``: the items written in between are missing from the sweep, and the first batch is drawn
before any sweep.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import torch
from tensordict import TensorDictBase
from torchrl.trainers import Trainer, TrainerHookBase

from torchrl_impper._torchrl_compat import register_first
from torchrl_impper.replay import ImpPERSchedule

LOG_PREFIX = "impper/"


class ImpPERScheduleHook(TrainerHookBase):
    """Steps :class:`~torchrl_impper.ImpPERSchedule` once per optimisation step, before the sample.

    Args:
        replay_buffer: the buffer sampled by :class:`~torchrl_impper.ImpPERSampler`; ``None``
            (the default) takes ``trainer.replay_buffer`` at :meth:`register`.
        td_error_fn: batch -> fresh ``|td_error|``; ``None`` takes
            ``trainer.loss_module.td_error`` (:meth:`ImpPERLoss.td_error`).

    Keyword Args:
        log_diagnostics: on a step that swept, log the sweep's diagnostics (``sum_ape``,
            ``exact_sum``, ...; ``estimated_sum``, ... at ``sweep_fraction < 1``) and the sweep
            count through the trainer's logger, each under ``"impper/<name>"``.
        **schedule_options: :class:`~torchrl_impper.ImpPERSchedule`'s keyword arguments
            (``refit_every`` and ``predict_every``, required; ``sweep_batch_size``, ``device``,
            ``sweep_fraction``, ``sweep_seed``), checked now by
            :meth:`ImpPERSchedule.check_options <torchrl_impper.ImpPERSchedule.check_options>`;
            the schedule is built at :meth:`register`.

    Attributes:
        sweeps: sweeps run so far. ``last_sweep``: the latest sweep's diagnostics.

    Examples:
        >>> hook = ImpPERScheduleHook(refit_every=1_000, predict_every=100)
        >>> hook.state_dict()
        {'sweeps': 0, 'schedule': None}

    ``hook.register(trainer)`` then builds the schedule from the trainer's buffer and loss.
    """

    def __init__(
        self,
        replay_buffer: Any | None = None,
        td_error_fn: Callable[[TensorDictBase], torch.Tensor] | None = None,
        *,
        log_diagnostics: bool = True,
        **schedule_options: Any,
    ) -> None:
        self.replay_buffer = replay_buffer
        self.td_error_fn = td_error_fn
        self.schedule_options = ImpPERSchedule.check_options(**schedule_options)
        self.log_diagnostics = log_diagnostics
        self.schedule: ImpPERSchedule | None = None
        self.sweeps = 0
        self.last_sweep: dict[str, float] | None = None
        self._unlogged: dict[str, float] | None = None

    def _build_schedule(self, trainer: Trainer) -> ImpPERSchedule:
        replay_buffer = self.replay_buffer if self.replay_buffer is not None else trainer.replay_buffer
        if replay_buffer is None:
            raise ValueError(
                "ImpPERScheduleHook found no replay buffer: give the trainer a replay_buffer, or "
                "build the hook with ImpPERScheduleHook(replay_buffer, ...)."
            )
        td_error_fn = self.td_error_fn
        if td_error_fn is None:
            td_error_fn = getattr(trainer.loss_module, "td_error", None)
            if td_error_fn is None:
                raise TypeError(
                    f"the trainer's loss ({type(trainer.loss_module).__name__}) has no td_error: "
                    "wrap it in torchrl_impper.ImpPERLoss (config group loss=impper), or build "
                    "the hook with td_error_fn=..."
                )
        return ImpPERSchedule(replay_buffer, td_error_fn, **self.schedule_options)

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """One schedule step; hands the trainer's batch on unchanged."""
        diagnostics = cast(ImpPERSchedule, self.schedule).step()  # built at register()
        if diagnostics is not None:
            self.sweeps += 1
            self.last_sweep = diagnostics
            self._unlogged = diagnostics
        return batch

    def log(self, batch: TensorDictBase) -> dict[str, float] | None:
        """A ``post_optim_log`` op: the diagnostics of a sweep run in this step, once."""
        diagnostics, self._unlogged = self._unlogged, None
        if diagnostics is None:
            return None
        out = {
            f"{LOG_PREFIX}{name}": float(value)
            for name, value in diagnostics.items()
            if isinstance(value, int | float) and math.isfinite(value)
        }
        out[f"{LOG_PREFIX}sweeps"] = float(self.sweeps)
        return out

    def register(self, trainer: Trainer, name: str = "impper_schedule") -> None:
        """Builds the schedule and puts it first among the trainer's ``process_optim_batch`` ops."""
        self.schedule = self._build_schedule(trainer)
        register_first(trainer, self)  # ahead of the trainer's own sample
        if self.log_diagnostics:
            trainer.register_op("post_optim_log", self.log)
        trainer.register_module(name, self)

    def state_dict(self) -> dict[str, Any]:
        """The step count (it decides the next sweep) and the sweep count.

        The sampler's fitted state is in the replay buffer's ``state_dict``.
        """
        return {
            "sweeps": self.sweeps,
            "schedule": None if self.schedule is None else self.schedule.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.sweeps = int(state_dict["sweeps"])
        if state_dict["schedule"] is not None:
            if self.schedule is None:
                raise RuntimeError("register the hook with its trainer before loading its state.")
            self.schedule.load_state_dict(state_dict["schedule"])
