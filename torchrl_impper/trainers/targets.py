"""TorchRL's target-network updaters, stepped over cached tensor lists.

TorchRL's ``SoftUpdate.step`` and ``HardUpdate.step`` walk the loss's parameter TensorDicts on
every call (a lookup and a check per parameter), and ``HardUpdate`` walks them even on the steps
where it copies nothing. These subclasses compute the same update with one
``torch._foreach_*`` call over lists built on the first step:

* :class:`ForeachSoftUpdate`: :math:`\\theta' \\leftarrow \\theta' + \\tau(\\theta - \\theta')`,
  TorchRL's ``lerp_(source, 1 - eps)``, bit for bit (the same kernel, one call for all tensors);
* :class:`ForeachHardUpdate`: :math:`\\theta' \\leftarrow \\theta` when the counter reaches the
  interval, TorchRL's counter and ``state_dict`` unchanged.

The lists hold the parameters' storage (``.data``): the optimiser and ``load_state_dict`` write
into that storage in place, so the lists stay current. Moving the loss to another device makes
new tensors; the lists are rebuilt when their first source is no longer the loss's.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.objectives import HardUpdate, SoftUpdate


class _CachedPairs:
    """The (source, target) storage lists of an initialised TorchRL ``TargetNetUpdater``."""

    # what the mixin reads of TorchRL's TargetNetUpdater (untyped): declared for the type checker only
    _sources: Any
    _targets: Any
    initialized: bool

    def _pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        first = next(iter(self._sources.values(True, True)))
        cached = getattr(self, "_cached_pairs", None)
        if cached is None or cached[2] is not first:
            sources, targets = self.tensor_pairs()
            cached = self._cached_pairs = ([s.data for s in sources], [t.data for t in targets], first)
        return cached[0], cached[1]

    def tensor_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The source parameters and their target tensors themselves, the objects the loss reads
        (a compiled step updates them in its graph, which must see those objects, not ``.data``
        aliases of them)."""
        self._check_initialised()
        sources, targets = [], []
        for key, source in self._sources.items(True, True):
            key = (f"target_{key[0]}", *key[1:]) if isinstance(key, tuple) else f"target_{key}"
            target = self._targets.get(key)
            if target.requires_grad:
                raise RuntimeError(f"the target parameter {key} is part of a graph.")
            sources.append(source)
            targets.append(target)
        return sources, targets

    def _check_initialised(self) -> None:
        if not self.initialized:
            name = type(self).__name__
            raise RuntimeError(f"{name} must be initialized (`{name}.init_()`) before calling step()")


class ForeachSoftUpdate(_CachedPairs, SoftUpdate):
    """TorchRL's :class:`~torchrl.objectives.SoftUpdate` in one ``torch._foreach_lerp_`` call."""

    @property
    def weight(self) -> float:
        """:math:`\\tau`, as the lerp's weight: ``1 - eps`` (TorchRL's ``eps`` is ``1 - tau``)."""
        return 1 - self.eps

    def step(self) -> None:
        self._check_initialised()
        sources, targets = self._pairs()
        torch._foreach_lerp_(targets, sources, self.weight)


class ForeachHardUpdate(_CachedPairs, HardUpdate):
    """TorchRL's :class:`~torchrl.objectives.HardUpdate`; the steps between copies only count."""

    counter: int  # HardUpdate's step counter (set in its __init__)

    def step(self) -> None:
        self._check_initialised()
        if self.counter == self.value_network_update_interval:
            sources, targets = self._pairs()
            torch._foreach_copy_(targets, sources)
            self.counter = 0
        else:
            self.counter += 1
