"""Reading run folders and aggregating results: the tools behind ``scripts/studies/`` and
``impper-report`` (:mod:`.report`)."""

from torchrl_impper.analysis.machine import environment, rss_bytes

__all__ = ["environment", "rss_bytes"]
