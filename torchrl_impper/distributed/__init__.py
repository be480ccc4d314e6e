"""Scale-out on Ray: the replay memory as a Ray actor (:mod:`.replay`, on TorchRL's
``RayReplayBuffer``) and collection on Ray workers (:mod:`.collector`, TorchRL's
``RayCollector``). Needs the ``distributed`` extra (``pip install -e '.[distributed]'``);
without Ray, :func:`torchrl_impper.trainers.config.validate` refuses ``collector.backend=ray``
and ``replay.backend=ray`` with one line naming the extra. This package root holds only what
the config checks and the CLI need, so importing it builds nothing.
"""

from torchrl_impper.distributed.runtime import (
    INSTALL_HINT,
    CollectorWorkerError,
    ray_init_config,
    ray_missing,
)

__all__ = ["INSTALL_HINT", "CollectorWorkerError", "ray_init_config", "ray_missing"]
