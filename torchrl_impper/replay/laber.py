"""LaBER: Large Batch Experience Replay (Lahire et al., ICML 2022), the LaBER-mean variant.

Each draw takes a large batch :math:`L` of :math:`mB` items uniformly from the memory, computes
their fresh TD errors in one no-grad pass of the current network, and keeps :math:`B` of them,
drawn with replacement in proportion to the fresh surrogate priorities

.. math::  p_i = |\\tilde\\delta_i| + \\epsilon, \\qquad P(j) = \\frac{p_j}{\\sum_{i \\in L} p_i},

with the weights of LaBER-mean (the paper's best variant; cpprb's ``LaBERmean``)

.. math::  u_j = \\frac{\\bar p_L}{p_j}, \\qquad \\bar p_L = \\frac{1}{mB} \\sum_{i \\in L} p_i,

so that :math:`\\frac{1}{B} \\sum_j u_j \\nabla l_j` is an unbiased estimate of the large batch's
mean gradient. The priorities are fresh at every step and nothing is stored between steps (no
sum-tree, no priority update); the cost is :math:`mB` forward passes per step. LaBER's priority
has no exponent: the paper samples in proportion to the gradient-norm surrogate :math:`|\\delta|`
itself. The weights go into the batch as TorchRL's ``priority_weight``, which
``ImpPERLoss(correction="per")`` and TorchRL's own losses apply.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from typing import Any, cast

import numpy as np
import torch
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay.checks import check_eps, check_positive_int, sampleable_size
from torchrl_impper.replay.schedule import ReplaySchedule, TDErrorFn, sweep_td_error

PriorityFn = Callable[[torch.Tensor], torch.Tensor]  # slots -> fresh |td_error| of those slots


class FreshPrioritySampler:
    """A sampler whose draw asks the learner's network for fresh ``|td_error|``: its
    ``priority_fn`` (slots -> fresh ``|td_error|``), which :class:`LaBERSchedule` sets.

    Subclasses draw inside :meth:`_refused_draw_changes_nothing` and read the fresh errors with
    :meth:`_fresh`, so that a refused draw leaves the random generators as they were.
    """

    priority_fn: PriorityFn | None
    _rng: torch.Generator | None  # TorchRL's buffer sets it to its generator (None: the global ones)

    @contextmanager
    def _refused_draw_changes_nothing(self) -> Iterator[None]:
        """Puts the sampler's generator back (torch's and NumPy's global ones where the buffer
        has none) when the body raises."""
        rng = self._rng
        torch_state = torch.random.get_rng_state() if rng is None else rng.get_state()
        numpy_state = np.random.get_state() if rng is None else None
        try:
            yield
        except BaseException:
            if numpy_state is None:
                cast(torch.Generator, rng).set_state(torch_state)
            else:
                torch.random.set_rng_state(torch_state)
                np.random.set_state(numpy_state)
            raise

    def _fresh(self, slots: torch.Tensor) -> torch.Tensor:
        """The fresh ``|td_error|`` of ``slots`` (float64); refuses a missing ``priority_fn`` and
        an answer of another length or with a negative or non-finite value."""
        if self.priority_fn is None:
            raise RuntimeError(
                f"{type(self).__name__} has no priority_fn: build LaBERSchedule(replay_buffer, "
                "loss.td_error) once, or pass priority_fn= (slots -> fresh |td_error|)."
            )
        fresh = self.priority_fn(slots).double()
        if fresh.shape != slots.shape or not ((fresh >= 0) & torch.isfinite(fresh)).all():
            raise ValueError(
                f"{type(self).__name__}: priority_fn returned {tuple(fresh.shape)} values for "
                f"{slots.numel()} slots, or a |td_error| that is negative or non-finite (nan, inf): "
                f"{fresh.tolist()[:8]}..."
            )
        return fresh


class LaBERSampler(FreshPrioritySampler, Sampler):
    """Draws ``factor * batch_size`` slots uniformly and keeps ``batch_size`` of them by fresh |d|.

    Args:
        factor: :math:`m`, the large batch's size in units of the batch (paper: 4 on Atari and
            MinAtar).
        eps: :math:`\\epsilon > 0`, added to every :math:`|\\tilde\\delta|` (cpprb: 1e-6).

    Keyword Args:
        priority_fn: maps a tensor of slots to the fresh ``|td_error|`` of those items (a CPU
            tensor of the same length). :class:`LaBERSchedule` sets it from the buffer and the
            loss's ``td_error``; until it is set, ``sample`` raises.

    The batch's ``priority_weight`` holds :math:`u_j`. The sampler keeps no state: its random draws
    use the buffer's generator (checkpointed with the buffer), and ``update_priority`` is TorchRL's
    no-op.
    """

    def __init__(self, factor: int = 4, eps: float = 1e-6, *, priority_fn: PriorityFn | None = None) -> None:
        self.factor = check_positive_int("factor", factor)
        self.eps = check_eps(eps)
        self.priority_fn = priority_fn

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        size = sampleable_size(storage, "LaBERSampler")
        with self._refused_draw_changes_nothing():
            large = torch.randint(size, (self.factor * batch_size,), generator=self._rng)
            priority = self._fresh(large) + self.eps
        pick = torch.multinomial(priority, batch_size, replacement=True, generator=self._rng)
        weight = priority.mean() / priority[pick]  # LaBER-mean
        return large[pick], {"priority_weight": weight.float()}

    def _empty(self) -> None:
        pass

    def dumps(self, path: Any) -> None:  # nothing to keep: the draws use the buffer's generator
        pass

    def loads(self, path: Any) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}(factor={self.factor}, eps={self.eps})"


class LaBERSchedule(ReplaySchedule):
    """Gives a buffer's :class:`LaBERSampler` (or any :class:`FreshPrioritySampler`, e.g.
    :class:`~torchrl_impper.RankLaBERSampler`) the network's fresh TD error; nothing per step.

    The sampler's ``priority_fn`` becomes :func:`~torchrl_impper.sweep_td_error` over the large
    batch's slots: the stored items, through the buffer's sampling transform, on ``device``, into
    ``td_error_fn`` (e.g. :meth:`ImpPERLoss.td_error`), so the learner and the draw see the same
    ``|d|``.

    Raises:
        TypeError: when the buffer is not sampled by a :class:`FreshPrioritySampler` in this process (a
            Ray replay actor cannot call the learner's network: use ``replay.backend=local``).
    """

    OPTION_CHECKS = {"sweep_batch_size": check_positive_int}

    def __init__(
        self,
        replay_buffer: ReplayBuffer,
        td_error_fn: TDErrorFn,
        *,
        sweep_batch_size: int = 1024,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        options = self.check_options(sweep_batch_size=sweep_batch_size, device=device)
        sampler = replay_buffer.sampler
        if not isinstance(sampler, FreshPrioritySampler):
            sampler_type = getattr(sampler, "sampler_type", type(sampler))
            where = " in a remote replay actor" if hasattr(sampler, "sampler_type") else ""
            raise TypeError(
                "LaBERSchedule needs a buffer sampled by torchrl_impper.LaBERSampler or RankLaBERSampler "
                f"in this process, got {sampler_type.__name__}{where}: LaBER's draw runs the learner's "
                "network, so keep the memory local (replay.backend=local)."
            )
        self._replay_buffer = replay_buffer
        self._batch_size, self._device = options["sweep_batch_size"], device
        self.use_td_error(td_error_fn)

    def use_td_error(self, td_error_fn: TDErrorFn) -> None:
        """Draws with ``td_error_fn`` from now on (the trainer passes its compiled step's
        :meth:`FusedStep.td_error <torchrl_impper.FusedStep.td_error>`: the same ``|d|``, one graph)."""
        self._replay_buffer.sampler.priority_fn = partial(
            _fresh_priorities, self._replay_buffer, td_error_fn, self._batch_size, self._device
        )


def _fresh_priorities(
    replay_buffer: ReplayBuffer,
    td_error_fn: TDErrorFn,
    batch_size: int,
    device: torch.device | str | None,
    index: torch.Tensor,
) -> torch.Tensor:
    return sweep_td_error(replay_buffer, td_error_fn, batch_size=batch_size, device=device, index=index)
