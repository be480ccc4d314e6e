"""Replay: writer (clock, timestamps) -> storage (GatherStorage; FrameStorage: image frames once, uint8) ->
sampler (PER; owns the estimator of Z~; tensor_sampler: PER on a tensor sum tree) -> schedule."""

from torchrl_impper.replay.estimator import FreshSumEstimator
from torchrl_impper.replay.frames import FrameStorage
from torchrl_impper.replay.laber import FreshPrioritySampler, LaBERSampler, LaBERSchedule
from torchrl_impper.replay.prioritized import CheckedPrioritizedSampler
from torchrl_impper.replay.rank import RankBasedSampler
from torchrl_impper.replay.rank_impper import RankImpPERSampler
from torchrl_impper.replay.rank_laber import RankLaBERSampler
from torchrl_impper.replay.sampler import IMPPER_STATE_FIELDS, ImpPERSampler, impper_state
from torchrl_impper.replay.schedule import (
    ImpPERSchedule,
    RealPrioritySchedule,
    ReplaySchedule,
    sweep_td_error,
)
from torchrl_impper.replay.storage import GatherStorage
from torchrl_impper.replay.sum_model import TDSumModel
from torchrl_impper.replay.sum_tree import TensorSumTree
from torchrl_impper.replay.tensor_impper import TensorImpPERSampler
from torchrl_impper.replay.tensor_sampler import TensorPrioritizedSampler
from torchrl_impper.replay.timestamps import SlotTimestamps
from torchrl_impper.replay.writer import TIMESTAMP_KEY, TimestampWriter

__all__ = [
    "TIMESTAMP_KEY",
    "IMPPER_STATE_FIELDS",
    "CheckedPrioritizedSampler",
    "FrameStorage",
    "FreshPrioritySampler",
    "FreshSumEstimator",
    "GatherStorage",
    "ImpPERSampler",
    "ImpPERSchedule",
    "LaBERSampler",
    "LaBERSchedule",
    "RankBasedSampler",
    "RankImpPERSampler",
    "RankLaBERSampler",
    "RealPrioritySchedule",
    "ReplaySchedule",
    "SlotTimestamps",
    "TDSumModel",
    "TensorImpPERSampler",
    "TensorPrioritizedSampler",
    "TensorSumTree",
    "TimestampWriter",
    "impper_state",
    "sweep_td_error",
]
