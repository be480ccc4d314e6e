"""What a result was measured on: recorded next to every study's numbers."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import time
from importlib.metadata import version
from pathlib import Path

PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium", "ale-py", "hydra-core", "numpy")


def environment(*extra_packages: str) -> dict[str, object]:
    """Machine, library versions (``PACKAGES`` and ``extra_packages``), git commit, date and the
    load average (1, 5, 15 min: other work on a shared machine), as one JSON-ready dict."""
    root = Path(__file__).resolve().parents[2]
    commit = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    return {
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "platform": platform.platform(),
        "processor": _cpu_name(),
        "cores": os.cpu_count(),
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
        "versions": {name: version(name) for name in (*PACKAGES, *extra_packages)},
        "commit": commit or None,
    }


def _cpu_name() -> str:
    """The CPU model from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def rss_bytes() -> dict[str, int]:
    """This process's resident memory now and its peak (``VmRSS``, ``VmHWM`` of
    ``/proc/self/status``), in bytes; empty where there is no ``/proc`` (not Linux)."""
    try:
        lines = Path("/proc/self/status").read_text().splitlines()
    except OSError:
        return {}
    names = {"VmRSS": "rss_bytes", "VmHWM": "peak_rss_bytes"}
    fields = (line.split(":", 1) for line in lines)
    return {names[name]: int(value.split()[0]) * 1024 for name, value in fields if name in names}


def maximum_rss(time_output: str) -> int:
    """The maximum resident set size, in bytes, in what ``/usr/bin/time -v`` printed."""
    found = re.search(r"Maximum resident set size \(kbytes\): (\d+)", time_output)
    if found is None:
        raise ValueError("no 'Maximum resident set size (kbytes)' line: give /usr/bin/time -v's output.")
    return int(found.group(1)) * 1024
