"""The replay components' Hydra nodes, made from the generated fields without importing the
classes, hold each constructor's arguments and defaults (trainers/component_nodes.py)."""

from __future__ import annotations

import dataclasses
import inspect

import pytest
import torch
from hydra.utils import get_object
from omegaconf import MISSING

from torchrl_impper.trainers import component_nodes as nodes
from torchrl_impper.trainers.component_fields import FIELDS

REGENERATE = "python -m torchrl_impper.trainers.component_nodes"


def test_the_generated_fields_are_the_constructors():
    assert nodes.fields_from_constructors() == FIELDS, f"component_fields.py is stale: run {REGENERATE}"
    assert nodes.fields_source(FIELDS) == nodes.FIELDS_FILE.read_text(), f"edited by hand: run {REGENERATE}"


@pytest.mark.parametrize("name", sorted(nodes.COMPONENTS))
def test_a_node_has_its_constructors_arguments_and_defaults(name):
    """Read from ``inspect.signature`` of the class itself, not through the generator."""
    source = nodes.COMPONENTS[name]
    target = get_object(source.target)
    parameters = list(inspect.signature(target.__init__).parameters.values())[1 + source.skip :]
    expected = {
        p.name: MISSING if p.default is p.empty else p.default
        for p in parameters
        if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in source.exclude
    }
    node = nodes.component_nodes()[name]
    defaults = {f.name: f.default for f in dataclasses.fields(node)}
    assert defaults.pop("_target_") == source.target and defaults.pop("_partial_") is True
    assert defaults == expected


def test_a_default_a_node_cannot_hold_is_refused_by_name():
    with pytest.raises(ValueError, match=r"default torch.float32 is not a Python literal.*exclude"):
        nodes.fields_source({"a_node": (("dtype", "Any", torch.float32),)})
    assert "MISSING" in nodes.fields_source({"a_node": (("alpha", "float", MISSING),)})
