"""TorchRL's proportional PER sampler, refusing the priority updates it would take silently.

TorchRL 0.14's :class:`~torchrl.data.PrioritizedSampler` writes whatever it is given: a NaN
priority turns the sum-tree's root NaN (every later draw is then garbage), a negative one makes
the tree inconsistent, and an index past the stored items gives an unwritten slot a priority, so
it can be drawn. :class:`CheckedPrioritizedSampler` is the same sampler, draws, weights,
checkpoints and all, with one change: :meth:`~CheckedPrioritizedSampler.update_priority` refuses
such input before anything changes, with the checks and messages of
:class:`~torchrl_impper.ImpPERSampler`. ``replay=per`` and ``replay=oracle`` use it.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay import checks


class CheckedPrioritizedSampler(PrioritizedSampler):
    """:class:`~torchrl.data.PrioritizedSampler` whose priority updates are checked first.

    Takes TorchRL's arguments unchanged, and refuses those TorchRL would take (a NaN ``alpha``,
    ``beta`` above 1, ``eps <= 0``) with :class:`~torchrl_impper.ImpPERSampler`'s checks. An update
    is refused, with nothing written, when a priority is NaN, inf or negative, when the priorities
    are neither one number nor one per index, or, on a 1-D storage, when an index is not an integer
    in ``0..len(storage)-1`` (``-1``, which TorchRL's ``MaxValueWriter`` uses for "not written",
    passes and is skipped as TorchRL skips it). On a multi-dimensional storage the index is
    TorchRL's to map and check.
    """

    def __init__(
        self, max_capacity: int, alpha: float, beta: float, eps: float = 1e-8, **kwargs: Any
    ) -> None:  # eps: TorchRL's default
        checks.check_positive_int("max_capacity", max_capacity)
        checks.check_alpha(alpha)
        checks.check_beta(beta)
        checks.check_eps(eps)
        super().__init__(max_capacity, alpha, beta, eps, **kwargs)

    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        index, checked = torch.as_tensor(index), torch.as_tensor(priority).detach()
        if storage is None or storage.ndim == 1:
            size = self._max_capacity if storage is None else len(storage)
            checks.check_slots(index, size, type(self).__name__, skip=-1)
            count = index.numel()
        else:
            count = index.shape[0] if index.ndim > 1 else index.numel()
        checks.check_priority(checked.cpu(), count)
        super().update_priority(index, priority, storage=storage)
