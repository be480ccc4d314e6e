"""No module of the package reaches a TorchRL private outside ``torchrl_impper/_torchrl_compat.py``.

An AST scan of every module. A private is a ``_name`` (one leading underscore, not a dunder or a
Hydra-style ``_name_``). It is TorchRL's when:

* it is read, written or overridden on ``self``/``cls``/``super()`` in a project class and a
  TorchRL, tensordict or torch base of that class defines it (in its class body, or as an
  instance attribute its source assigns): then the compat module must declare it for that base
  in ``PRIVATE_ATTRIBUTES``; a name the bases do not define is the class's own;
* it is read on any other object (``collector._carrier``, ``getattr(x, "_name")``) and the
  name occurs anywhere in TorchRL's or tensordict's sources, or the compat module declares it:
  then only the compat module may read it (or ``DIRECT_READS`` names the module and the name).
"""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import re
import textwrap
from pathlib import Path
from typing import cast

import pytest
import tensordict
import torchrl

import torchrl_impper
from torchrl_impper import _torchrl_compat as compat

PACKAGE = Path(torchrl_impper.__file__).parent
FOREIGN = ("torchrl", "tensordict", "torch")
ATTRIBUTE_CALLS = ("getattr", "setattr", "hasattr", "delattr")


def is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__") and not name.endswith("_")


def defined_names(tree: ast.AST) -> set[str]:
    """Private names a source defines: functions, classes, assigned names and attributes, and the
    constant names given to ``setattr`` / ``__setattr__``."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            setter = (isinstance(func, ast.Name) and func.id == "setattr") or (
                isinstance(func, ast.Attribute) and func.attr == "__setattr__"
            )
            named = node.args[1] if isinstance(func, ast.Name) and len(node.args) > 1 else node.args[0]
            if setter and isinstance(named, ast.Constant) and isinstance(named.value, str):
                names.add(named.value)
    return {name for name in names if is_private(name)}


@functools.cache
def torchrl_source() -> str:
    """The text of every module of the installed TorchRL and tensordict."""
    paths = (
        path for package in (torchrl, tensordict) for path in Path(package.__file__).parent.rglob("*.py")
    )
    return "\n".join(path.read_text(errors="replace") for path in paths)


@functools.cache
def used_by_torchrl(name: str) -> bool:
    return re.search(rf"\b{name}\b", torchrl_source()) is not None


@functools.cache
def parsed(path: str) -> ast.Module:
    return ast.parse(Path(path).read_text())


def class_node(cls: type) -> ast.ClassDef | None:
    """``cls``'s definition, found through its functions' files (TorchRL re-exports its classes
    under a package ``__module__``, where ``inspect.getsource`` looks in vain; a decorated
    function may point at its decorator's file, so each file is tried)."""
    for value in vars(cls).values():
        function = inspect.unwrap(getattr(value, "fget", value))
        code = getattr(function, "__code__", None)
        if code is None or not code.co_filename.endswith(".py"):
            continue
        for node in ast.walk(parsed(code.co_filename)):
            if isinstance(node, ast.ClassDef) and node.name == cls.__name__:
                return node
    return None


@functools.cache
def foreign_members(cls: type) -> frozenset[str]:
    """Private names the TorchRL, tensordict and torch classes in ``cls``'s MRO define."""
    names = set()
    for base in cls.__mro__:
        if base.__module__.split(".")[0] in FOREIGN:
            names |= {name for name in vars(base) if is_private(name)}
            node = class_node(base)
            names |= set() if node is None else defined_names(node)  # None: a C class
    return frozenset(names)


def declared_for(cls: type) -> set[str]:
    return {name for base in cls.__mro__ for name in compat.PRIVATE_ATTRIBUTES.get(base, {})}


def _is_self(node: ast.AST) -> bool:
    if isinstance(node, ast.Name):
        return node.id in ("self", "cls")
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "super"


class Scan(ast.NodeVisitor):
    """Collects ``"path:line: what"`` for each undeclared TorchRL private in one module."""

    def __init__(self, relpath: str, module: object) -> None:
        self.relpath, self.module = relpath, module
        self.classes: list[type | None] = []
        self.found: list[str] = []

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        outer = self.classes[-1] if self.classes else self.module
        self.classes.append(getattr(outer, node.name, None))
        for item in node.body:  # overrides of a base's private hook
            if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef) and is_private(item.name):
                self._on_self(item.name, item.lineno, f"def {item.name}")
        self.generic_visit(node)
        self.classes.pop()

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if is_private(node.attr):
            self._access(node.value, node.attr, node.lineno, ast.unparse(node))
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func, args = node.func, node.args
        if isinstance(func, ast.Name) and func.id in ATTRIBUTE_CALLS and len(args) > 1:
            name = args[1]
            if isinstance(name, ast.Constant) and isinstance(name.value, str) and is_private(name.value):
                self._access(args[0], name.value, node.lineno, ast.unparse(node))
        self.generic_visit(node)

    def _access(self, receiver: ast.AST, name: str, line: int, text: str) -> None:
        if _is_self(receiver) and self.classes:
            self._on_self(name, line, text)
        elif (used_by_torchrl(name) or name in declared_names()) and (
            (self.relpath, name) not in compat.DIRECT_READS
        ):
            self.found.append(f"{self.relpath}:{line}: {text} (a private of another object)")

    def _on_self(self, name: str, line: int, text: str) -> None:
        cls = self.classes[-1] if self.classes else None
        if cls is None or not isinstance(cls, type):
            return
        if name in foreign_members(cls) and name not in declared_for(cls):
            self.found.append(f"{self.relpath}:{line}: {text} (inherited from TorchRL, undeclared)")


@functools.cache
def declared_names() -> frozenset[str]:
    return frozenset(name for names in compat.PRIVATE_ATTRIBUTES.values() for name in names)


def undeclared_private_access(package: Path = PACKAGE) -> list[str]:
    """Every access the rules above refuse, in the modules under ``package``."""
    found = []
    for path in sorted(package.rglob("*.py")):
        relpath = path.relative_to(package).as_posix()
        if relpath == "_torchrl_compat.py":
            continue
        dotted = ".".join(("torchrl_impper", *path.relative_to(package).with_suffix("").parts))
        module = importlib.import_module(dotted.removesuffix(".__init__"))
        scan = Scan(relpath, module)
        scan.visit(ast.parse(path.read_text()))
        found += scan.found
    return found


def test_no_torchrl_private_outside_the_compat_module():
    found = undeclared_private_access()
    assert not found, (
        f"torchrl {torchrl.__version__}: these reach TorchRL privates outside "
        "torchrl_impper/_torchrl_compat.py; move each into a function there (or declare an "
        "inherited one in PRIVATE_ATTRIBUTES):\n" + "\n".join(found)
    )


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("def f(collector):\n    return collector._carrier\n", "collector._carrier"),
        ("def f(s):\n    return getattr(s, '_sum_tree', None)\n", "getattr(s, '_sum_tree', None)"),
        ("def f(s):\n    return s._own_thing\n", None),  # not a TorchRL name
        ("def f(node):\n    return node._target_\n", None),  # Hydra's key, not a private
    ],
)
def test_the_scan_tells_torchrl_privates_from_others(source, expected):
    scan = Scan("example.py", None)
    scan.visit(ast.parse(source))
    assert [line.split(": ", 1)[1].split(" (")[0] for line in scan.found] == ([expected] if expected else [])


def test_the_scan_checks_inherited_privates_against_the_declarations():
    from torchrl.data import PrioritizedSampler

    class Example(PrioritizedSampler):
        def read(self):
            return self._sum_tree, self._eps, self._tree_argmax

    scan = Scan("example.py", None)
    scan.classes.append(Example)
    scan.visit(ast.parse(textwrap.dedent(inspect.getsource(Example.read))))
    assert scan.found == ["example.py:2: self._tree_argmax (inherited from TorchRL, undeclared)"]


def process_state_writes(tree: ast.AST) -> list[str]:
    """What a source does that Hydra's public API is there for, or that leaks into other code:
    an import from ``hydra._internal``, an assignment to ``sys.argv`` (or a slice of it), a write
    into ``os.environ`` (``os.environ[k] = v``, ``os.environ.update``/``setdefault``/``putenv``)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hydra._internal"):
            found.append(f"{node.lineno}: from {node.module} import")
        elif isinstance(node, ast.Import):
            internal = [alias.name for alias in node.names if alias.name.startswith("hydra._internal")]
            found += [f"{node.lineno}: import {name}" for name in internal]
        elif isinstance(node, ast.Assign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                base = target.value if isinstance(target, ast.Subscript) else target
                if ast.unparse(base) in ("sys.argv", "os.environ"):
                    found.append(f"{node.lineno}: {ast.unparse(target)} = ...")
        elif isinstance(node, ast.Call) and ast.unparse(node.func) in (
            "os.environ.update",
            "os.environ.setdefault",
            "os.putenv",
        ):
            found.append(f"{node.lineno}: {ast.unparse(node.func)}(...)")
    return found


def test_the_package_uses_hydras_public_api_and_leaves_argv_and_the_environment_alone():
    """Issue #47: a Hydra upgrade cannot break the app through a private import, and no state is
    handed to a job through the command line or the environment."""
    found = [
        f"{path.relative_to(PACKAGE)}:{line}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line in process_state_writes(ast.parse(path.read_text()))
    ]
    assert not found, "\n".join(found)


@pytest.mark.parametrize(
    "source",
    [
        "from hydra._internal.core_plugins.basic_sweeper import BasicSweeper\n",
        "import sys\nsys.argv[1:] = ['x']\n",
        "import os\nos.environ['X'] = '1'\n",
        "import os\nos.environ.update(X='1')\n",
    ],
)
def test_the_process_state_scan_finds_each_kind(source):
    assert len(process_state_writes(ast.parse(source))) == 1


RUN_MODULES = ("torchrl_impper.trainers.run", "torchrl_impper.trainers.learner")


def run_privates() -> frozenset[str]:
    """The private names the ``Run`` and its ``Learner`` define (methods and attributes)."""
    from torchrl_impper.trainers.learner import Learner
    from torchrl_impper.trainers.run import Run

    return frozenset(name for cls in (Run, Learner) for name in defined_names(cast(ast.AST, class_node(cls))))


def private_reads(tree: ast.AST, names: frozenset[str]) -> list[str]:
    """Each ``x._name`` (or ``getattr(x, "_name")``) of one of ``names`` in a source, and each
    private name it imports from the run's or the learner's module."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in RUN_MODULES:
            found += [f"{node.lineno}: import {a.name}" for a in node.names if is_private(a.name)]
        elif isinstance(node, ast.Attribute) and node.attr in names:
            found.append(f"{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.Call) and ast.unparse(node.func) in ATTRIBUTE_CALLS and len(node.args) > 1:
            name = node.args[1]
            if isinstance(name, ast.Constant) and name.value in names:
                found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_scripts_and_tests_use_the_runs_public_face():
    """Issue #47: benchmarks, studies and tests drive a run through its hooks, ``iteration``,
    ``train_step`` and the ``Learner``, never a private of either (``_iteration``, ``_next``,
    ``_clock``, ...)."""
    names = run_privates()
    assert {"_next", "_clock", "_loop", "_log"} <= names  # the scan knows what it looks for
    root = Path(__file__).resolve().parents[2]  # the repository
    assert (root / "scripts" / "benchmarks" / "bench_speed.py").exists()
    found = [
        f"{path.relative_to(root)}:{line}"
        for folder in ("scripts", "tests")
        for path in sorted((root / folder).rglob("*.py"))
        for line in private_reads(ast.parse(path.read_text()), names)
    ]
    assert not found, "\n".join(found)


def test_the_run_private_scan_finds_a_read():
    names = frozenset({"_next"})
    assert len(private_reads(ast.parse("trainer._next['log'] = 0\n"), names)) == 1
    assert len(private_reads(ast.parse("getattr(trainer, '_next')\n"), names)) == 1
    assert private_reads(ast.parse("trainer.next_log\n"), names) == []
    assert len(private_reads(ast.parse("from torchrl_impper.trainers.run import Run, _scalar\n"), names)) == 1
