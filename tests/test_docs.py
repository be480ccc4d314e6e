"""The examples in docs/*.md run (doctest), and the pages' relative links resolve."""

from __future__ import annotations

import doctest
import logging
import re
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


ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([*ROOT.glob("*.md"), *DOCS, *(ROOT / "results").glob("*/README.md")])
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    """Every relative link of the README, CONTRIBUTING, CHANGELOG, docs/*.md and the results
    folders' READMEs names a file or folder that is in the repository (a moved results file
    breaks none)."""
    targets = [t for t in LINK.findall(page.read_text()) if "://" not in t and not t.startswith("mailto:")]
    missing = [t for t in targets if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing paths: {missing}"
