"""torchrl-impper: Imp-PER replay components for TorchRL.

The data path, one module per step::

    env -> collector                          (trainers/frame_collector.py: FrameCollector, one env's
                                               frames into TorchRL's batch without its per-frame stack)
        -> TimestampWriter                    (replay/writer.py: the clock, per-item timestamps)
        -> storage                            (TorchRL's LazyTensorStorage; replay/frames.py:
                                               FrameStorage, image frames once as uint8)
        -> ImpPERSampler                      (replay/sampler.py: PER + p_j, predicted Z, min_q;
                                               replay/laber.py: LaBER's large-batch draw;
                                               replay/tensor_sampler.py, tensor_impper.py: PER and
                                               Imp-PER on a tensor sum tree)
             ^ ImpPERSchedule.step()          (replay/schedule.py: sweep/refit every K, predict every D)
        -> ImpPERLoss                         (objectives/loss.py: w = clip(q/p), v = (q/min_q)^-beta;
                                               objectives/adapters.py: what each TorchRL loss weights)
        -> optimizer                         (trainers/fused_step.py: FusedStep, loss -> grad -> clip
                                               -> Adam as one compiled graph; trainers/fused_replay.py:
                                               FusedReplayStep, PER's draw and priority write inside it)
        -> rb.update_tensordict_priority()    (|td| written back, slots re-stamped)
"""

from importlib.metadata import version as _version

from torchrl_impper._console import quiet_known_noise, quiet_torchrl_logger
from torchrl_impper.objectives import (
    ImpPERLoss,
    LossAdapter,
    effective_sample_size,
    impper_weights,
    loss_adapter,
    priority_from_forward,
    priority_from_method,
    register_loss_adapter,
)
from torchrl_impper.replay import (
    IMPPER_STATE_FIELDS,
    CheckedPrioritizedSampler,
    FrameStorage,
    GatherStorage,
    ImpPERSampler,
    ImpPERSchedule,
    LaBERSampler,
    LaBERSchedule,
    RankBasedSampler,
    RankImpPERSampler,
    RankLaBERSampler,
    RealPrioritySchedule,
    ReplaySchedule,
    TDSumModel,
    TensorImpPERSampler,
    TensorPrioritizedSampler,
    TensorSumTree,
    TimestampWriter,
    impper_state,
    sweep_td_error,
)
from torchrl_impper.schemes import REPLAY_SCHEMES, make_replay_buffer, make_schedule
from torchrl_impper.trainers.frame_collector import FrameCollector
from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.fused_step import FusedStep

__version__ = _version("torchrl-impper")

# TorchRL's INFO lines only where asked (RL_LOGGING_LEVEL), its colour codes only on a terminal
quiet_torchrl_logger()
quiet_known_noise()  # two third-party lines a compiled run printed, by name (_console.py)

__all__ = [
    "REPLAY_SCHEMES",
    "CheckedPrioritizedSampler",
    "FrameCollector",
    "FrameStorage",
    "FusedReplayStep",
    "FusedStep",
    "GatherStorage",
    "ImpPERLoss",
    "IMPPER_STATE_FIELDS",
    "ImpPERSampler",
    "ImpPERSchedule",
    "LaBERSampler",
    "LaBERSchedule",
    "RankBasedSampler",
    "RankImpPERSampler",
    "RankLaBERSampler",
    "LossAdapter",
    "RealPrioritySchedule",
    "ReplaySchedule",
    "TDSumModel",
    "TensorImpPERSampler",
    "TensorPrioritizedSampler",
    "TensorSumTree",
    "TimestampWriter",
    "effective_sample_size",
    "impper_state",
    "impper_weights",
    "loss_adapter",
    "make_replay_buffer",
    "make_schedule",
    "priority_from_forward",
    "priority_from_method",
    "register_loss_adapter",
    "sweep_td_error",
]

# In TorchRL's own trainers (torchrl.trainers.algorithms): the schedule as a trainer hook, the loss
# wrapper with the names those trainers read, and the Hydra configs (docs/api.md).
from torchrl_impper.integrations import (  # noqa: E402
    ImpPERScheduleHook,
    ImpPERTrainerLoss,
    register_impper_configs,
)

__all__ += ["ImpPERScheduleHook", "ImpPERTrainerLoss", "register_impper_configs"]
