"""Parallel runs (pytest-xdist, ``-n 2 --dist loadgroup``: the README's and CI's command).

Each test module goes to one worker as a whole, so its module fixtures (a training run, a wheel
build) are built once; the modules that start a local Ray form one group, ``ray``, so that two Ray
clusters never start side by side (a second ``ray.init()`` on the machine joins the first one
instead of starting its own). Without xdist the marks do nothing.
"""

from __future__ import annotations

import pytest


@pytest.hookimpl(tryfirst=True)  # before xdist reads the marks into the node ids
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
