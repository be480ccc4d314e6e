"""The package's subpackages import downhill only: no subpackage imports one that imports it
back, directly or through others (docs/api.md, "Where things live")."""

from __future__ import annotations

import ast
import subprocess
import sys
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


def test_replay_reads_no_config_files():
    """``replay/`` holds TorchRL components only: nothing in it imports Hydra, OmegaConf or the
    config folder's location (``schemes.py``, above it, turns a scheme's config into its objects)."""

    def reads_configs(module: str) -> bool:
        return module == "torchrl_impper.config_nodes" or module.split(".")[0] in ("hydra", "omegaconf")

    found = []
    for path in (PACKAGE / "replay").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            found += [(path.name, name) for name in names if reads_configs(name)]
    assert not found, f"replay/ imports config machinery: {found}"
    assert (PACKAGE / "schemes.py").is_file()


def _printed(code: str) -> str:
    """What ``code`` prints, run in a fresh interpreter (what it imports is its own)."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_the_trainers_app_leaves_torchrls_config_groups_out():
    """TorchRL's config package stores its own ``env``, ``collector`` and ``logger`` groups in
    Hydra's global ConfigStore when imported; the trainer's app, whose groups have those names,
    must not import it (docs/api.md: why the trainer's component nodes are not TorchRL's)."""
    code = (
        "import sys\n"
        "import torchrl_impper.train\n"
        "assert 'torchrl.trainers.algorithms.configs' not in sys.modules\n"
        "import torchrl.trainers.algorithms.configs\n"
        "from hydra.core.config_store import ConfigStore\n"
        "print(sorted(g for g in ('env', 'collector', 'logger') if ConfigStore.instance().list(g)))\n"
    )
    assert _printed(code).split() == ["['collector',", "'env',", "'logger']"]


def test_the_package_loads_its_exports_on_use_and_not_torch_with_itself():
    """``import torchrl_impper`` imports no torch (so ``impper-train`` refuses a bad command line
    before loading it), and every name the stub exports resolves (docs/api.md)."""
    code = (
        "import sys\n"
        "import torchrl_impper\n"
        "print(sorted(m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules))\n"
        "print([n for n in torchrl_impper.__all__ if not hasattr(torchrl_impper, n)])\n"
        "print(' '.join(torchrl_impper.__all__))\n"
        "print('torchrl' in sys.modules)\n"
    )
    before, missing, exports, loaded = _printed(code).splitlines()
    assert before == "[]" and missing == "[]" and loaded == "True"
    assert {"ImpPERSampler", "ImpPERLoss", "make_replay_buffer"} <= set(exports.split())
