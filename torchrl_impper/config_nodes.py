"""Where the YAML configs live (:data:`CONFIG_DIR`), and Hydra ``_target_`` dataclasses derived
from constructor signatures (in the style of hydra-zen's ``builds``), so that a constructor's
defaults have one owner: the constructor.

:func:`builds` turns each parameter into a field of the same name, typed where Hydra can check
the annotation (``int``, ``float``, ``bool``, ``str``, and those or ``None``) and ``Any``
otherwise, defaulting to the parameter's default or ``MISSING``.

Examples:
    >>> from torchrl_impper.replay.laber import LaBERSampler
    >>> node = builds(LaBERSampler, exclude=("priority_fn",))
    >>> from omegaconf import OmegaConf
    >>> print(OmegaConf.to_yaml(OmegaConf.structured(node)), end="")
    factor: 4
    eps: 1.0e-06
    _target_: torchrl_impper.replay.laber.LaBERSampler
"""

from __future__ import annotations

import inspect
from dataclasses import field, make_dataclass
from pathlib import Path
from typing import Any, Optional, cast

from omegaconf import MISSING


def _config_dir() -> str:
    """``configs/`` as installed inside the package (a wheel: ``torchrl_impper/configs``, setup.py),
    else the repository's top-level ``configs/`` beside the package (a checkout, ``pip install -e``)."""
    package = Path(__file__).resolve().parent
    installed = package / "configs"
    return str(installed if (installed / "config.yaml").is_file() else package.parent / "configs")


CONFIG_DIR = _config_dir()
# a replay scheme's nodes (configs/replay/<name>.yaml); TorchRL's buffer builds the first three
# itself (they are ``_partial_``)
REPLAY_COMPONENTS = ("storage", "sampler", "writer", "schedule", "loss")
BUFFER_COMPONENTS = REPLAY_COMPONENTS[:3]

# annotation text (the package uses postponed annotations) -> the type Hydra checks
_HYDRA_TYPES: dict[str, Any] = {kind.__name__: kind for kind in (int, float, bool, str)}
_HYDRA_TYPES.update({f"{name} | None": Optional[kind] for name, kind in list(_HYDRA_TYPES.items())})  # noqa: UP045


def constructor_signature(target: Any) -> inspect.Signature:
    """The signature a ``_target_`` is called with (a class's ``__init__``: TorchRL's samplers
    define ``__new__(cls, *args, **kwargs)``, which ``inspect.signature(cls)`` would report)."""
    return inspect.signature(cast(Any, target).__init__ if isinstance(target, type) else target)


def arguments(target: Any, *, skip: int = 0) -> dict[str, inspect.Parameter]:
    """``target``'s named parameters (``self`` and ``*args`` / ``**kwargs`` left out), after the
    first ``skip`` of them."""
    named = [
        parameter
        for name, parameter in constructor_signature(target).parameters.items()
        if name != "self" and parameter.kind not in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD)
    ]
    return {parameter.name: parameter for parameter in named[skip:]}


FieldSpec = tuple[str, str, Any]  # (name, the Hydra type's name: a key of _HYDRA_TYPES or "Any", default)


def field_specs(target: Any, *, skip: int = 0) -> list[FieldSpec]:
    """``(name, Hydra type name, default)`` for each parameter of ``target`` after the first
    ``skip``: plain data, which :data:`torchrl_impper.trainers.component_fields.FIELDS` keeps."""
    specs = []
    for parameter in arguments(target, skip=skip).values():
        annotation = parameter.annotation
        text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
        default = MISSING if parameter.default is parameter.empty else parameter.default
        specs.append((parameter.name, text if text in _HYDRA_TYPES else "Any", default))
    return specs


def as_field(spec: FieldSpec) -> tuple[str, Any, Any]:
    """A :data:`FieldSpec` as ``make_dataclass`` takes it: ``(name, type, dataclasses.field)``."""
    name, kind, default = spec
    return name, _HYDRA_TYPES.get(kind, Any), field(default=default)


def builds_fields(target: Any, *, skip: int = 0) -> list[tuple[str, Any, Any]]:
    """``(name, type, dataclasses.field)`` for each parameter of ``target`` after the first ``skip``."""
    return [as_field(spec) for spec in field_specs(target, skip=skip)]


def node(
    target_path: str,
    fields: list[tuple[str, Any, Any]],
    *,
    bases: tuple[type, ...] = (),
    name: str | None = None,
    doc: str | None = None,
) -> type:
    """A dataclass named ``name`` (by default ``<class>Config``) with ``fields`` and ``_target_``
    (``target_path``), on ``bases``, with the docstring ``doc``."""
    made = make_dataclass(
        name or f"{target_path.rpartition('.')[2]}Config",
        [*fields, ("_target_", str, field(default=target_path))],
        bases=bases,
    )
    made.__doc__ = doc
    return made


def builds(
    target: Any,
    *,
    skip: int = 0,
    exclude: tuple[str, ...] = (),
    bases: tuple[type, ...] = (),
    extra: tuple[tuple[str, Any, Any], ...] = (),
    target_path: str | None = None,
    name: str | None = None,
    doc: str | None = None,
) -> type:
    """A dataclass with one field per parameter of ``target`` (after the first ``skip``, without
    ``exclude``), then ``extra`` fields (``(name, type, dataclasses.field(...))``) and
    ``_target_`` (``target_path``, by default ``target``'s import path), on ``bases``, with the
    docstring ``doc``."""
    fields = [spec for spec in builds_fields(target, skip=skip) if spec[0] not in exclude]
    path = target_path or f"{target.__module__}.{target.__qualname__}"
    return node(path, [*fields, *extra], bases=bases, name=name or f"{target.__name__}Config", doc=doc)
