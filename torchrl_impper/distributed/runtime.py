"""Ray as an optional dependency: one clear message when it is missing, one ``ray.init`` config.

Every Ray owner in a run (the replay actor, the collector workers) receives the same
``ray_init_config`` and goes through TorchRL's runtime lease: the first one starts Ray (or joins
the cluster at ``ray.address``), the last one to close shuts a Ray instance it started down.
"""

from __future__ import annotations

import importlib.util
from typing import Any

INSTALL_HINT = "pip install -e '.[distributed]'"


class CollectorWorkerError(RuntimeError):
    """A collector worker died; the replay buffer and the learner are intact."""


def ray_missing(option: str) -> str | None:
    """The one-line error for ``option`` (e.g. ``"replay.backend=ray"``) when Ray is not
    importable; ``None`` when it is."""
    if importlib.util.find_spec("ray") is not None:
        return None
    return f"{option} needs Ray, which is not installed: {INSTALL_HINT}"


def ray_init_config(ray_cfg: Any) -> dict[str, Any]:
    """Keyword arguments for ``ray.init``.

    ``ray.address=null`` starts a private Ray instance on this machine, bound to the loopback
    interface, with ``ray.num_cpus`` CPUs (null: all cores) and no dashboard. Any other address
    (``auto``, ``ray://head:10001``) joins that cluster, whose size is its own.
    """
    if ray_cfg.address is None:
        return {
            "num_cpus": ray_cfg.num_cpus,
            "include_dashboard": False,
            "_node_ip_address": "127.0.0.1",
            "log_to_driver": ray_cfg.log_to_driver,
        }
    return {"address": ray_cfg.address, "log_to_driver": ray_cfg.log_to_driver}
