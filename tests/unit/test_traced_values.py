"""``compile.guards=tensors``: what the step read from Python, held and compared
(:mod:`torchrl_impper.trainers.traced_values`), on real modules and optimisers, no compile."""

from __future__ import annotations

import types

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictParams

from torchrl_impper.replay.checks import OptionError
from torchrl_impper.trainers.traced_values import (
    KEPT_GUARDS,
    TracedValueChanged,
    TracedValues,
    compile_options,
    keep_tensor_and_state_guards,
)


class Net(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.body = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 1))
        self.scale = 2.0
        self.report_diagnostics = False
        self.params = TensorDictParams(TensorDict(w=torch.zeros(2)), no_convert=True)


def _held(net: Net, opt: torch.optim.Optimizer) -> TracedValues:
    traced = TracedValues(
        lambda: [("net", net), ("opt.param_groups", opt.param_groups)], skip=("report_diagnostics",)
    )
    traced.fix()
    return traced


@pytest.fixture
def parts():
    net = Net()
    return net, torch.optim.Adam(net.parameters(), lr=1e-3)


@pytest.mark.parametrize(
    ("change", "undo", "match"),
    [
        (
            lambda net, opt: opt.param_groups[0].__setitem__("lr", 0.5),
            lambda net, opt: opt.param_groups[0].__setitem__("lr", 1e-3),
            r"opt.param_groups\[0\]\['lr'\] was 0.001 at the compiled step's first call and is 0.5 now",
        ),
        (
            lambda net, opt: setattr(net, "scale", 3.0),
            lambda net, opt: setattr(net, "scale", 2.0),
            r"net.scale was 2.0 at .* is 3.0 now",
        ),
        (lambda net, opt: net.eval(), lambda net, opt: net.train(), r"net.training was True .* is False now"),
        (
            lambda net, opt: setattr(net.body, "2", torch.nn.Linear(4, 1)),
            None,
            r"net.body.2 held one object at .* holds another now",
        ),
        (
            lambda net, opt: net.register_forward_pre_hook(lambda *args: None),
            None,
            r"net._forward_pre_hooks held 0 items at .* holds 1 now",
        ),
        (
            lambda net, opt: opt.add_param_group({"params": [torch.nn.Parameter(torch.zeros(1))]}),
            lambda net, opt: opt.param_groups.pop(),
            r"opt.param_groups held 1 items at .* holds 2 now",
        ),
        (
            lambda net, opt: setattr(net.body[0], "weight", torch.nn.Parameter(torch.zeros(4, 3))),
            None,
            r"net.body.0.weight held one object at .* holds another now",
        ),
    ],
    ids=[
        "lr",
        "a setting",
        "training",
        "a module replaced",
        "a hook added",
        "a group added",
        "a parameter replaced",
    ],
)
def test_a_change_is_refused_naming_it(parts, change, undo, match) -> None:
    net, opt = parts
    traced = _held(net, opt)
    traced.check()  # unchanged: passes
    change(net, opt)
    with pytest.raises(TracedValueChanged, match=match) as refused:
        traced.check()
    assert "compile.guards=all" in str(refused.value)  # the fix is named
    if undo is not None:
        undo(net, opt)
        traced.check()  # put back: the next check passes


def test_what_is_not_held(parts) -> None:
    """A skipped key (set by the caller for every call), a tensor's values (dynamo's tensor guards
    see those) and a TensorDictParams' own fields are not held."""
    net, opt = parts
    traced = _held(net, opt)
    net.report_diagnostics = True
    with torch.no_grad():
        net.body[0].weight.add_(1.0)
    net.params._last_op = "something"
    traced.check()


def test_a_nan_setting_is_equal_to_itself(parts) -> None:
    net, opt = parts
    net.scale = float("nan")
    traced = _held(net, opt)
    traced.check()


def test_verify_checks_once_per_call(parts) -> None:
    """verify() is the call's check, skipped once after a passing check() (a caller that checked
    before changing anything)."""
    net, opt = parts
    traced = _held(net, opt)
    traced.check()
    net.scale = 5.0
    traced.verify()  # the check() above stands for this call
    with pytest.raises(TracedValueChanged, match="net.scale"):
        traced.verify()


def test_compile_options() -> None:
    assert compile_options("all") is None
    assert compile_options("tensors") == {"guard_filter_fn": keep_tensor_and_state_guards}
    with pytest.raises(
        OptionError, match=r"guards must be one of all, tensors, got guards='some'"
    ) as refused:
        compile_options("some")
    assert refused.value.option == "guards"


def test_the_filter_keeps_tensor_and_state_guards_only() -> None:
    kinds = [
        "TENSOR_MATCH",
        "GRAD_MODE",
        "TYPE_MATCH",
        "ID_MATCH",
        "HASATTR",
        "EQUALS_MATCH",
        "SEQUENCE_LENGTH",
    ]
    entries = [types.SimpleNamespace(guard_type=kind) for kind in kinds]
    assert keep_tensor_and_state_guards(entries) == [True, True, False, False, False, True, False]
    assert {"TENSOR_MATCH", "GLOBAL_STATE", "SHAPE_ENV"} <= KEPT_GUARDS
