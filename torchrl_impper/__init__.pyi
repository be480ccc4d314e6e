# The package's exports, for type checkers and for its lazy attributes: lazy_loader's attach_stub
# (__init__.py) reads these imports and imports each module on the first use of one of its names.
from .integrations import ImpPERScheduleHook as ImpPERScheduleHook
from .integrations import ImpPERTrainerLoss as ImpPERTrainerLoss
from .integrations import register_impper_configs as register_impper_configs
from .objectives import ImpPERLoss as ImpPERLoss
from .objectives import LossAdapter as LossAdapter
from .objectives import effective_sample_size as effective_sample_size
from .objectives import impper_weights as impper_weights
from .objectives import loss_adapter as loss_adapter
from .objectives import priority_from_forward as priority_from_forward
from .objectives import priority_from_method as priority_from_method
from .objectives import register_loss_adapter as register_loss_adapter
from .replay import IMPPER_STATE_FIELDS as IMPPER_STATE_FIELDS
from .replay import CheckedPrioritizedSampler as CheckedPrioritizedSampler
from .replay import FrameStorage as FrameStorage
from .replay import GatherStorage as GatherStorage
from .replay import ImpPERSampler as ImpPERSampler
from .replay import ImpPERSchedule as ImpPERSchedule
from .replay import LaBERSampler as LaBERSampler
from .replay import LaBERSchedule as LaBERSchedule
from .replay import RankBasedSampler as RankBasedSampler
from .replay import RankImpPERSampler as RankImpPERSampler
from .replay import RankLaBERSampler as RankLaBERSampler
from .replay import RealPrioritySchedule as RealPrioritySchedule
from .replay import ReplaySchedule as ReplaySchedule
from .replay import TDSumModel as TDSumModel
from .replay import TensorImpPERSampler as TensorImpPERSampler
from .replay import TensorPrioritizedSampler as TensorPrioritizedSampler
from .replay import TensorSumTree as TensorSumTree
from .replay import TimestampWriter as TimestampWriter
from .replay import impper_state as impper_state
from .replay import sweep_td_error as sweep_td_error
from .schemes import REPLAY_SCHEMES as REPLAY_SCHEMES
from .schemes import make_replay_buffer as make_replay_buffer
from .schemes import make_schedule as make_schedule
from .trainers.frame_collector import (
    FrameCollector as FrameCollector,
)
from .trainers.fused_replay import (
    FusedReplayStep as FusedReplayStep,
)
from .trainers.fused_step import (
    FusedStep as FusedStep,
)

__version__: str
