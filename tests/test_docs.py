"""The examples in docs/*.md run (doctest)."""

from __future__ import annotations

import doctest
import logging
from pathlib import Path

import pytest
from torchrl._utils import logger as torchrl_logger

DOCS = sorted((Path(__file__).resolve().parents[1] / "docs").glob("*.md"))


@pytest.mark.parametrize("page", [p for p in DOCS if ">>> " in p.read_text()], ids=lambda p: p.name)
def test_doc_examples_run(page):
    level = torchrl_logger.level
    torchrl_logger.setLevel(logging.WARNING)  # its storage-init INFO line goes to stdout
    try:
        result = doctest.testfile(str(page), module_relative=False, optionflags=doctest.ELLIPSIS)
    finally:
        torchrl_logger.setLevel(level)
    assert result.attempted > 0
    assert result.failed == 0
