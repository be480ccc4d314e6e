"""What an algorithm hands to the shared off-policy loop."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_impper.objectives import ImpPERLoss
from torchrl_impper.trainers.frame_collector import Act

LossWrapper = Callable[..., ImpPERLoss]  # the replay scheme's correction: wraps a TorchRL loss


class OptimizerLike(Protocol):
    """What the loop and the checkpoint use of ``Agent.optimizer``: a ``torch.optim.Optimizer``,
    or TD3's :class:`~torchrl_impper.trainers.td3.DelayedPolicyUpdates` (two of them)."""

    def step(self) -> object: ...

    def zero_grad(self, set_to_none: bool = True) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state_dict: dict[str, Any], /) -> None: ...


def adam(params: Iterable[torch.Tensor], algo: Any, *, lr: float | None = None) -> torch.optim.Adam:
    """The trainers' Adam at ``lr`` (by default ``algo.lr``) and ``algo.adam_eps``. With
    ``algo.fused_adam`` (the default) it is PyTorch's fused kernel, one call for every tensor
    instead of a loop over them: the same update as the default, rounded differently (the
    CHANGELOG names the change). ``algo.fused_adam=false`` is PyTorch's default loop, the
    arithmetic of the runs made before the change."""
    return torch.optim.Adam(
        params, lr=algo.lr if lr is None else lr, eps=algo.adam_eps, fused=True if algo.fused_adam else None
    )


def annealing_step(module: Any) -> Callable[[int], None]:
    """``module.step(frames)`` for TorchRL's ``EGreedyModule`` and ``OrnsteinUhlenbeckProcessModule``,
    whose step runs, once per frame,

    .. math::

        \\epsilon \\leftarrow \\max\\left(\\epsilon_{end},\\
            \\epsilon - \\frac{\\epsilon_{init} - \\epsilon_{end}}{N}\\right),

    five tensor ops a frame for as long as the run lasts. Both modules refuse a rising schedule
    (:math:`\\epsilon_{end} > \\epsilon_{init}`), so once :math:`\\epsilon` sits at
    :math:`\\epsilon_{end}` each further frame's maximum is :math:`\\epsilon_{end}` again: this
    skips those frames and leaves :math:`\\epsilon` as they would, bit for bit. DDPG's unannealed
    OU process (:math:`\\epsilon_{init} = \\epsilon_{end} = 1`) is there from its first frame;
    DQN's epsilon after ``algo.eps_frames``."""

    def step(frames: int) -> None:
        if float(module.eps) != float(module.eps_end):
            module.step(frames)

    return step


@dataclass
class Agent:
    """The algorithm-specific parts; everything else is built by :mod:`.build` and run by :mod:`.run`.

    Attributes:
        loss: the wrapped loss (its ``loss_module`` is TorchRL's DQN, DDPG, TD3 or SAC loss).
        policy: the exploration policy the collector runs.
        greedy_policy: the deterministic policy used for evaluation.
        exploration_step: advances the exploration schedule by a number of frames.
        target_updater: TorchRL's hard or soft target-network updater (on the inner loss).
        optimizer: one optimiser over every trained parameter.
        loss_keys: the output keys summed for ``backward``.
        grad_clip: max gradient norm.
        act: ``policy`` as plain tensor code on one frame (:class:`~.frame_collector.Act`), the
            faster path of :class:`~.frame_collector.FrameCollector`: DQN's and DDPG's; ``None``
            where the algorithm has none (TD3, SAC: the collector calls ``policy``).
    """

    loss: ImpPERLoss
    policy: TensorDictModuleBase
    greedy_policy: TensorDictModuleBase
    exploration_step: Callable[[int], None]
    target_updater: TargetNetUpdater
    optimizer: OptimizerLike
    loss_keys: tuple[str, ...]
    grad_clip: float
    act: Act | None = None
