"""TorchRL's console lines: no INFO unless asked, colour codes only on a terminal (issue #33)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest
import torchrl  # noqa: F401  (sets up the logger the package quiets)

import torchrl_impper  # noqa: F401  (quiets TorchRL's logger)
from torchrl_impper._console import KNOWN_NOISE, PlainUnlessTerminal, quiet_torchrl_logger

WRITE_AND_WARN = (
    "import torch, logging; from torchrl.data import LazyTensorStorage; "
    "LazyTensorStorage(4).set(torch.arange(2), torch.zeros(2, 3)); "
    "logging.getLogger('torchrl').warning('a warning')"
)
# the package quiets TorchRL when TorchRL is imported after it, and at once when before it
PACKAGE_FIRST, TORCHRL_FIRST = "import torchrl_impper; ", "import torchrl; import torchrl_impper; "


def piped(first: str = PACKAGE_FIRST, **environ: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "RL_LOGGING_LEVEL"} | environ
    code = first + WRITE_AND_WARN
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize("first", [PACKAGE_FIRST, TORCHRL_FIRST], ids=["package-first", "torchrl-first"])
def test_a_redirected_run_gets_no_info_lines_and_no_colour_codes(first):
    out = piped(first)
    assert "\x1b[" not in out
    assert "Initialized LazyTensorStorage" not in out
    assert out.strip().endswith("[torchrl][WARNING]    a warning")


@pytest.mark.slow
def test_info_lines_come_back_when_asked_still_without_colour_codes():
    out = piped(RL_LOGGING_LEVEL="INFO")
    assert "[torchrl][INFO]    Initialized LazyTensorStorage" in out and "\x1b[" not in out


@pytest.mark.parametrize(("no_color", "coloured"), [(False, True), (True, False)])
def test_a_terminal_keeps_torchrls_colours_unless_no_color(no_color, coloured, monkeypatch):
    logger = quiet_torchrl_logger()
    (formatter,) = [h.formatter for h in logger.handlers if isinstance(h.formatter, PlainUnlessTerminal)]
    if no_color:
        monkeypatch.setenv("NO_COLOR", "1")
    else:
        monkeypatch.delenv("NO_COLOR", raising=False)
    primary, secondary = os.openpty()
    with os.fdopen(secondary, "w") as terminal:
        handler = logging.StreamHandler(terminal)
        handler.setFormatter(PlainUnlessTerminal(handler, formatter.coloured))
        record = logging.LogRecord("torchrl", logging.WARNING, __file__, 1, "a warning", None, None)
        line = handler.format(record)
    os.close(primary)
    assert ("\x1b[" in line) is coloured
    assert line.endswith("a warning\x1b[92m [END]\x1b[0m" if coloured else "[torchrl][WARNING]    a warning")


def test_quieting_twice_wraps_once():
    logger = quiet_torchrl_logger()
    formatters = [h.formatter for h in logger.handlers]
    assert [h.formatter for h in quiet_torchrl_logger().handlers] == formatters
    assert not any(isinstance(f.coloured, PlainUnlessTerminal) for f in formatters)


# Inductor imports cpp_extension (its logger warns); tensordict reads the deprecated flag as here
NOISY = (
    "import torch; torch.compile(lambda x: x * 2)(torch.ones(2)); "
    "torch._dynamo.config.inline_inbuilt_nn_modules"
)


def noise(first: str) -> str:
    env = {**os.environ, "CUDA_HOME": "/usr/local"}  # the message needs a CUDA_HOME and no CUDA
    proc = subprocess.run([sys.executable, "-c", first + NOISY], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stderr


@pytest.mark.slow
def test_the_known_third_party_noise_is_dropped_by_name_only():
    """Without the package both lines print (so the test can fail); with it neither does, and
    another FutureWarning still prints."""
    (_, deprecated, _), (_, no_cuda, _) = KNOWN_NOISE
    bare = noise("")
    assert deprecated in bare and no_cuda in bare
    quiet = noise("import torchrl_impper, warnings; warnings.warn('other', FutureWarning); ")
    assert deprecated not in quiet and no_cuda not in quiet
    assert "FutureWarning: other" in quiet
