"""torchrl-impper: Imp-PER replay components for TorchRL.

The package's exports (``__init__.pyi`` lists them) are each imported on first use (lazy_loader's
``attach_stub``, SPEC 1), so ``import torchrl_impper`` loads neither torch
nor TorchRL, and ``impper-train`` refuses a misspelt key before it loads them.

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

import lazy_loader as _lazy

from torchrl_impper._console import quiet_known_noise, quiet_torchrl_once_imported

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
__version__ = _version("torchrl-impper")

# TorchRL's INFO lines only where asked (RL_LOGGING_LEVEL), its colour codes only on a terminal
quiet_torchrl_once_imported()
quiet_known_noise()  # two third-party lines a compiled run printed, by name (_console.py)
