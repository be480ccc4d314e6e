"""One option, one default: a sampler that re-declares an option of a class it derives from (the
tensor tree's ``TensorImpPERSampler`` re-declares ``ImpPERSampler``'s estimator options,
``RankImpPERSampler`` ``RankBasedSampler``'s) gives it that class's default, so a change of
default in one cannot leave the other behind. The one deliberate difference: the tensor trees hold
their priorities in float64 (``dtype``), where TorchRL's C++ trees hold float32
(docs/api.md, the tensor sum tree)."""

from __future__ import annotations

import inspect

import pytest

import torchrl_impper.replay as replay

SAMPLERS = [getattr(replay, name) for name in replay.__all__ if name.endswith("Sampler")]
DELIBERATE = {("TensorImpPERSampler", "dtype"), ("TensorPrioritizedSampler", "dtype")}


def defaults(cls: type) -> dict[str, object]:
    parameters = inspect.signature(cls.__init__).parameters.values()
    return {p.name: p.default for p in parameters if p.default is not inspect.Parameter.empty}


def shared_defaults(cls: type) -> list[tuple[str, str, object, object]]:
    """(base, option, the class's default, the base's) for each option ``cls`` and a base with its
    own constructor both give a default."""
    own = defaults(cls)
    found = []
    for base in cls.__mro__[1:]:
        if "__init__" in vars(base) and base is not object:
            for name, value in defaults(base).items():
                if name in own:
                    found.append((base.__name__, name, own[name], value))
    return found


@pytest.mark.parametrize("cls", SAMPLERS, ids=lambda cls: cls.__name__)
def test_a_redeclared_option_keeps_its_bases_default(cls):
    differ = [
        f"{cls.__name__}.{name}={mine!r}, {base}.{name}={theirs!r}"
        for base, name, mine, theirs in shared_defaults(cls)
        if mine != theirs and (cls.__name__, name) not in DELIBERATE
    ]
    assert not differ, "\n".join(differ)


def test_the_scan_sees_the_redeclared_estimator_options():
    names = {
        name for base, name, _, _ in shared_defaults(replay.TensorImpPERSampler) if base == "ImpPERSampler"
    }
    assert {"num_fragments", "rho_sum", "rho_min", "feature", "stamp", "history", "dtype"} <= names
    deliberate = [
        (b, n) for b, n, mine, theirs in shared_defaults(replay.TensorImpPERSampler) if mine != theirs
    ]
    assert deliberate == [("ImpPERSampler", "dtype"), ("PrioritizedSampler", "dtype")]
