"""Collection on Ray workers through TorchRL's ``Collector(backend="ray")`` (a ``RayCollector``).

``collector.num_workers`` actors each run a TorchRL ``Collector`` over their own environment
(worker ``i`` seeded ``seed + i``) and ``frames_per_batch / num_workers`` frames per batch;
``sync=True`` makes one learner iteration wait for one batch from every worker, so a run
collects the same frames per iteration as a local run and the updates-per-frame ratio is kept.
With the replay buffer in a Ray actor the workers write their batches straight into it (the
collector then yields ``None``); otherwise their batches come back to the learner, which
extends its local buffer. The learner's policy weights (epsilon included) go to the workers
before every batch (``update_after_each_batch``).

A worker that writes into the replay actor would ask it for ``write_count`` at every frame to
decide whether the frame is a random-action one (TorchRL's rule with a buffer), one round trip
per frame; so those workers get no random-action warm-up and explore with the policy from the
first frame (DQN: epsilon-greedy from ``eps_start``; DDPG: OU noise). Learning still starts
after ``init_random_frames``. Workers that send batches to the learner keep the warm-up, split
evenly between them.

Random-action frames carry no policy outputs (``action_value``, ``param``) while policy frames
do, and a worker writing into the buffer has no preallocated batch to fill them with zeros, so
each worker drops those outputs (the losses recompute them) before writing.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial
from typing import Any

from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExcludeTransform

from torchrl_impper.distributed.runtime import CollectorWorkerError, ray_init_config
from torchrl_impper.envs import make_env


class WorkerCollector(Collector):
    """TorchRL's ``Collector``, as each Ray worker runs it, with a one-line ``repr``: Ray names a
    worker's log lines after the first line of its ``repr`` and prints the rest as log output, and
    TorchRL's ``repr`` of a collector (its env, policy and settings) is a multi-line dump."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frames_per_batch={self.frames_per_batch})"


def make_ray_collector(cfg: Any, env: EnvBase, policy: Any, replay_service: Any = None) -> Any:
    """TorchRL's Ray collector for ``cfg.collector``; ``replay_service``: the
    :class:`~torchrl.data.RayReplayBuffer` the workers write into, or ``None`` to send their
    batches to the learner."""
    col = cfg.collector
    policy_outputs = sorted(set(policy.out_keys) - set(env.action_keys))
    return Collector(
        [partial(make_env, cfg.env, seed=cfg.seed + worker) for worker in range(col.num_workers)],
        policy,
        backend="ray",
        sync=True,
        frames_per_batch=col.frames_per_batch,
        total_frames=col.total_frames,
        init_random_frames=col.init_random_frames if replay_service is None else 0,
        storing_device="cpu",
        replay_buffer=replay_service,
        update_after_each_batch=True,
        collector_class=WorkerCollector,
        collector_kwargs={"postproc": ExcludeTransform(*policy_outputs)},
        ray_init_config=ray_init_config(cfg.ray),
        remote_configs={"num_cpus": cfg.ray.worker_cpus},
    )


def collect(collector: Any) -> Iterator[Any]:
    """Iterates ``collector``, turning a dead Ray worker into :class:`CollectorWorkerError`."""
    from ray.exceptions import RayActorError

    try:
        yield from collector
    except RayActorError as err:
        raise CollectorWorkerError(
            f"a collector worker died ({type(err).__name__}: {str(err).splitlines()[0]})"
        ) from err
