"""Per-step maintenance of the replay memory: one ``schedule.step()`` per training iteration.

* :class:`ImpPERSchedule` runs Algorithm 1, lines 5-16: every ``refit_every`` (K) steps a sweep of
  the whole memory with the current network refits the sum model; every ``predict_every`` (D)
  steps the sum and ``min_q`` are predicted and smoothed. The first call sweeps at once, so the
  bootstrap rows of eq. 9 exist before the first corrected batch.
  With ``sweep_fraction`` :math:`f < 1` a sweep evaluates a uniform random subset of each
  fragment (about :math:`f n_f` items, drawn with the schedule's own seeded, checkpointed
  generator) and the sampler estimates each fragment's fresh sum from it, so a sweep costs about
  :math:`f` of a full one.
* :class:`RealPrioritySchedule` is the "real priority" oracle of the paper's Fig. 2 (and the
  cost ATDC-PER pays): every ``refresh_every`` (R) steps it sweeps and writes every fresh priority
  into the sum-tree.
* :class:`ReplaySchedule` itself does nothing, for uniform replay and plain PER.

Call ``step()`` before sampling the iteration's batch (the paper's order).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.checkpoint import GlobalRNGState
from torchrl.data import ReplayBuffer

from torchrl_impper._torchrl_compat import priority_eps, sum_tree
from torchrl_impper.replay.checks import bind_options, check_positive_int, check_sweep_fraction
from torchrl_impper.replay.rank import RankBasedSampler
from torchrl_impper.replay.rank_impper import RankImpPERSampler
from torchrl_impper.replay.sampler import ImpPERSampler
from torchrl_impper.replay.staleness import staleness

TDErrorFn = Callable[[TensorDictBase], torch.Tensor]


class SweepStopped(Exception):
    """A sweep given up between two of its batches because a stop was asked for (``stopped()``);
    a schedule's :meth:`~ReplaySchedule.step` raises it with the schedule and the global RNG as
    they were before that step, so the step can run again from a checkpoint written then."""


def _never() -> bool:
    return False


@torch.no_grad()
def sweep_td_error(
    replay_buffer: ReplayBuffer,
    td_error_fn: TDErrorFn,
    *,
    batch_size: int = 1024,
    device: torch.device | str | None = None,
    index: torch.Tensor | None = None,
    stopped: Callable[[], bool] = _never,
) -> torch.Tensor:
    """Fresh ``|td_error|`` of every stored item in slot order (or of the slots ``index``, in its
    order), computed in batches; a CPU tensor of length ``len(storage)`` (or ``len(index)``).

    Reads contiguous slices of the storage (views, no gather) or, with ``index``, gathers
    ``batch_size`` slots at a time, and applies the buffer's sampling transform so the network
    sees what ``rb.sample()`` would give it. ``stopped`` is asked before each batch; raises
    :class:`SweepStopped` when it says yes (a sweep of a 1e6 Atari memory takes minutes).
    """
    storage, transform = replay_buffer.storage, replay_buffer.transform
    size = len(storage) if index is None else len(index)
    chunks = []
    for start in range(0, size, batch_size):
        if stopped():
            raise SweepStopped(f"{start:,} of {size:,} items swept")
        end = min(size, start + batch_size)
        data = storage.get(slice(start, end) if index is None else index[start:end])
        if len(transform):
            data = transform(data)
        if device is not None and torch.device(device) != getattr(storage, "device", None):
            data = data.to(device)  # (TensorDict.to walks every entry, even to where it is)
        chunks.append(td_error_fn(data).reshape(-1).cpu())
    return torch.cat(chunks)


def _as_given(name: str, value: Any) -> Any:
    return value


def _check_seed(name: str, value: Any) -> int:
    if isinstance(value, bool) or int(value) != value:
        raise ValueError(f"{name} must be an integer, got {name}={value!r}.")
    return int(value)


class ReplaySchedule:
    """The no-op schedule (uniform replay, PER); counts steps and checkpoints the count.

    A schedule is built once its buffer exists, so each class checks its keyword options in
    :meth:`check_options`, which needs no buffer: the constructor calls it, and so does the
    trainer's config check before anything is built.
    """

    #: keyword option -> its check, called as ``check(name, value)`` and returning the value taken
    OPTION_CHECKS: ClassVar[dict[str, Callable[[str, Any], Any]]] = {}

    def __init__(self) -> None:
        self.steps = 0
        self.stopped: Callable[[], bool] = _never  # asked between a sweep's batches (the trainer's stop flag)

    @classmethod
    def check_options(cls, **options: Any) -> dict[str, Any]:
        """The constructor's keyword options (those after the buffer and the TD-error function),
        with its defaults filled in and each checked by :attr:`OPTION_CHECKS`: a ``TypeError``
        names a missing or unknown one, a ``ValueError`` a bad value."""
        given = bind_options(cls, options)
        return {name: cls.OPTION_CHECKS.get(name, _as_given)(name, value) for name, value in given.items()}

    def step(self) -> dict[str, float] | None:
        """Advances one training step; returns sweep diagnostics on steps that swept. A sweep
        given up for a stop raises :class:`SweepStopped`, the step count as before the step."""
        self.steps += 1
        try:
            return self._on_step()
        except SweepStopped:
            self.steps -= 1
            raise

    def _on_step(self) -> dict[str, float] | None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {"steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.steps = int(state["steps"])


class _SweepingSchedule(ReplaySchedule):
    """A schedule that sweeps the memory; its subclasses pass it options already checked."""

    OPTION_CHECKS = {"sweep_batch_size": check_positive_int}

    def __init__(
        self,
        replay_buffer: ReplayBuffer,
        td_error_fn: TDErrorFn,
        *,
        sweep_batch_size: int,
        device: torch.device | str | None,
    ) -> None:
        super().__init__()
        self.replay_buffer = replay_buffer
        self.td_error_fn = td_error_fn
        self.sweep_batch_size = sweep_batch_size
        self.device = device

    def sweep(self, index: torch.Tensor | None = None) -> torch.Tensor:
        """Fresh ``|td_error|`` of the whole memory, or of the slots ``index``; given up for a
        stop (:class:`SweepStopped`) with the global RNG as before it (a TD error may draw:
        SAC's and TD3's target actions)."""
        rng = GlobalRNGState()
        before = rng.state_dict()
        try:
            return sweep_td_error(
                self.replay_buffer,
                self.td_error_fn,
                batch_size=self.sweep_batch_size,
                device=self.device,
                index=index,
                stopped=self.stopped,
            )
        except SweepStopped:
            rng.load_state_dict(before)
            raise


class ImpPERSchedule(_SweepingSchedule):
    """Refit every ``refit_every`` steps (K), predict every ``predict_every`` steps (D).

    Args:
        replay_buffer: a buffer whose sampler is an :class:`ImpPERSampler` or a
            :class:`~torchrl_impper.RankImpPERSampler` (whose sweeps refit its rank sketch; it has
            nothing to predict).
        td_error_fn: maps a batch to fresh ``|td_error|`` without gradient, e.g.
            :meth:`ImpPERLoss.td_error`.

    Keyword Args:
        refit_every: K (paper: 1e5 Atari DDQN, 1e4 MuJoCo DDPG).
        predict_every: D (paper: 1e4).
        sweep_batch_size: items per forward pass in a sweep.
        device: where the sweep's batches go (the network's device).
        sweep_fraction: :math:`f \\in (0, 1]`, the share of each fragment a sweep evaluates.
            1 (the default) sweeps every item, exactly as without the option; below 1 each
            fragment's fresh sum is estimated from a uniform random subset of
            :math:`\\lceil f n_f \\rceil` of its :math:`n_f` items (unbiased), the sweep's
            diagnostics are named ``estimated_*``, and a sweep costs about :math:`f` of a full
            one. Settable between steps (:attr:`sweep_fraction`).
        sweep_seed: seeds the generator that draws the subsets; its state is in
            :meth:`state_dict`, so a resumed run draws the same subsets.

    On a step that sweeps, the smoothed state is set to the values the sweep measured (exact, or
    estimated at :math:`f < 1`), so no prediction follows on that step.
    """

    OPTION_CHECKS = {
        **_SweepingSchedule.OPTION_CHECKS,
        "refit_every": check_positive_int,
        "predict_every": check_positive_int,
        "sweep_fraction": lambda name, value: check_sweep_fraction(value),
        "sweep_seed": _check_seed,
    }

    def __init__(
        self,
        replay_buffer: ReplayBuffer,
        td_error_fn: TDErrorFn,
        *,
        refit_every: int,
        predict_every: int,
        sweep_batch_size: int = 1024,
        device: torch.device | str | None = None,
        sweep_fraction: float = 1.0,
        sweep_seed: int = 0,
    ) -> None:
        sampler = replay_buffer.sampler
        # a remote buffer's sampler handle names the class of the sampler it reaches
        sampler_type = getattr(sampler, "sampler_type", type(sampler))
        if not issubclass(sampler_type, (ImpPERSampler, RankImpPERSampler)):
            raise TypeError(
                "ImpPERSchedule needs a buffer sampled by torchrl_impper.ImpPERSampler (or "
                "RankImpPERSampler), got "
                f"{sampler_type.__name__}."
            )
        options = self.check_options(
            refit_every=refit_every,
            predict_every=predict_every,
            sweep_batch_size=sweep_batch_size,
            device=device,
            sweep_fraction=sweep_fraction,
            sweep_seed=sweep_seed,
        )
        super().__init__(
            replay_buffer, td_error_fn, sweep_batch_size=options["sweep_batch_size"], device=device
        )
        self.refit_every, self.predict_every = options["refit_every"], options["predict_every"]
        self._sweep_fraction = options["sweep_fraction"]
        self.generator = torch.Generator().manual_seed(options["sweep_seed"])

    @property
    def sweep_fraction(self) -> float:
        """:math:`f`: the share of each fragment a sweep evaluates (1: every item)."""
        return self._sweep_fraction

    @sweep_fraction.setter
    def sweep_fraction(self, value: float) -> None:
        self._sweep_fraction = check_sweep_fraction(value)  # refused before anything changes

    def _on_step(self) -> dict[str, float] | None:
        if self.steps == 1 or self.steps % self.refit_every == 0:
            return self.refit()
        if self.steps % self.predict_every == 0:
            self.replay_buffer.sampler.predict()
        return None

    def refit(self) -> dict[str, float]:
        """What a sweep step runs: sweep the memory (all of it, or at :math:`f < 1` the subset
        :meth:`draw_subset` draws) and refit the sampler's estimator; returns its diagnostics."""
        sampler = self.replay_buffer.sampler
        if self._sweep_fraction == 1.0:
            return sampler.refit(self.sweep())
        drawn_from = self.generator.get_state()
        index = self.draw_subset()
        try:
            fresh = self.sweep(index)
        except SweepStopped:  # the subset is drawn again when the step runs again
            self.generator.set_state(drawn_from)
            raise
        return sampler.refit(fresh, index=index)

    def draw_subset(self) -> torch.Tensor:
        """The slots a sub-sampled sweep evaluates: from each fragment of the sampler's
        :meth:`~ImpPERSampler.fragment_starts`, :math:`\\lceil f n_f \\rceil` slots drawn
        uniformly without replacement with :attr:`generator`; sorted, int64."""
        starts = np.asarray(self.replay_buffer.sampler.fragment_starts(), dtype=np.int64)
        size = len(self.replay_buffer.storage)
        picks = []
        for start, count in zip(starts.tolist(), np.diff(np.append(starts, size)).tolist(), strict=True):
            keep = min(count, max(1, math.ceil(self._sweep_fraction * count)))
            picks.append(torch.randperm(count, generator=self.generator)[:keep] + start)
        return torch.cat(picks).sort().values

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "sweep_generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores the step count and, when saved (not by versions before ``sweep_fraction``),
        the subset generator."""
        super().load_state_dict(state)
        if "sweep_generator" in state:
            self.generator.set_state(state["sweep_generator"])


class RealPrioritySchedule(_SweepingSchedule):
    """Every ``refresh_every`` steps (R), overwrite every stored priority with its fresh value.

    Works with any :class:`~torchrl.data.PrioritizedSampler`. ``refresh_every=1`` samples from
    the exact real distribution at O(memory) network evaluations per step. A
    :class:`~torchrl_impper.RankBasedSampler` is re-sorted after each refresh, so its ranks are
    then the exact fresh ones.
    """

    OPTION_CHECKS = {**_SweepingSchedule.OPTION_CHECKS, "refresh_every": check_positive_int}

    def __init__(
        self,
        replay_buffer: ReplayBuffer,
        td_error_fn: TDErrorFn,
        *,
        refresh_every: int,
        sweep_batch_size: int = 1024,
        device: torch.device | str | None = None,
    ) -> None:
        options = self.check_options(
            refresh_every=refresh_every, sweep_batch_size=sweep_batch_size, device=device
        )
        super().__init__(
            replay_buffer, td_error_fn, sweep_batch_size=options["sweep_batch_size"], device=device
        )
        self.refresh_every = options["refresh_every"]

    def _on_step(self) -> dict[str, float] | None:
        if self.steps != 1 and self.steps % self.refresh_every:
            return None
        fresh = self.sweep()
        out = {"refreshed_items": float(fresh.numel())}
        sampler = self.replay_buffer.sampler
        if isinstance(sampler, RankBasedSampler):  # fresh ranks: the refresh, then an exact sort
            out |= sampler.rank_staleness(fresh)
            self.replay_buffer.update_priority(torch.arange(fresh.numel()), fresh)
            sampler.resort()
            return out
        tree = sum_tree(sampler)  # None if remote
        if tree is not None:  # how stale the tree was, before the refresh replaces it
            stored = np.asarray(tree[np.arange(fresh.numel())], dtype=np.float64)
            real = (fresh.double().numpy() + priority_eps(sampler)) ** sampler.alpha
            out |= staleness(stored, real)
        self.replay_buffer.update_priority(torch.arange(fresh.numel()), fresh)
        return out
