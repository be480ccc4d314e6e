"""The package's subpackages import downhill only: no subpackage imports one that imports it
back, directly or through others (docs/api.md, "Where things live")."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "torchrl_impper"


def _unit(module: str) -> str:
    """``torchrl_impper.replay.sampler`` -> ``replay``."""
    return module.split(".")[1]


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts == ("__init__",):  # the top-level re-exports import everything by design
            continue
        source = parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("torchrl_impper."):
                target = _unit(node.module)
                if target != source:
                    edges.setdefault(source, set()).add(target)
    return edges


def test_no_subpackage_imports_one_that_imports_it_back():
    edges = _edges()

    def reachable(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in edges.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    cycles = sorted((a, b) for a, targets in edges.items() for b in targets if a in reachable(b))
    assert not cycles, f"import cycles between subpackages: {cycles}"
    assert "trainers" in edges and "envs" not in edges  # the scan sees the package
