"""The console: TorchRL's logger quiet unless asked, and the job label of a sweep.

TorchRL 0.14.1 sets up its logger (``logging.getLogger("torchrl")``, ``torchrl/_utils.py``) at
import: level ``RL_LOGGING_LEVEL`` (default ``INFO``), one stream handler on stdout whose
formatter wraps every line in ANSI colour codes, whether or not stdout is a terminal. So a run
redirected to a file got lines such as ``\\x1b[92m... [torchrl][INFO]\\x1b[0m Initialized
LazyTensorStorage ...``. :func:`quiet_torchrl_logger` changes two things and nothing else; it runs
once TorchRL is imported (:func:`quiet_torchrl_once_imported`, called when ``torchrl_impper`` is
imported: at once if TorchRL is, else right after TorchRL's own import, which resets its logger,
so that importing ``torchrl_impper`` does not import TorchRL, and a command line the config check
refuses is refused without loading torch):

* without ``RL_LOGGING_LEVEL`` in the environment, the logger's level is ``WARNING`` (TorchRL's
  INFO lines are asked for with ``RL_LOGGING_LEVEL=INFO``, as TorchRL documents);
* the colour codes are written only to a terminal, and never under ``NO_COLOR``
  (https://no-color.org); elsewhere a line reads ``2026-12-21 00:12:22,419 [torchrl][INFO]
  Initialized ...``.

Two third-party lines that every compiled run printed and that ask nothing of the user are
dropped by name, nothing else (:func:`quiet_known_noise`, also at import; :data:`KNOWN_NOISE`
lists them with their source).

In a ``-m`` sweep the jobs of a parallel launcher (joblib) print into one terminal at once, so
every line a job prints (:func:`labelled`, and its progress bar) starts with ``[job N]``, Hydra's
``hydra.job.num``, the number the sweep's own checks name a bad job by. A single run prints no
label. The label is the process's, as a logging formatter is: a job sets it on start
(:func:`set_job_label`) and clears it on exit, since joblib's workers run one job after another.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import logging
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from types import ModuleType

TORCHRL_LOGGER = "torchrl"
_job = {"label": ""}  # the running sweep job's "[job N] ", or "" outside a sweep
PLAIN_FORMAT = "%(asctime)s [%(name)s][%(levelname)s]    %(message)s"


class PlainUnlessTerminal(logging.Formatter):
    """``coloured``'s lines where the handler's stream is a terminal (and ``NO_COLOR`` is unset),
    the same lines without colour codes elsewhere. Decided per record: the stream may change."""

    def __init__(self, handler: logging.StreamHandler, coloured: logging.Formatter) -> None:
        super().__init__(PLAIN_FORMAT)
        self.handler, self.coloured = handler, coloured

    def format(self, record: logging.LogRecord) -> str:
        isatty = getattr(self.handler.stream, "isatty", None)
        terminal = bool(isatty and isatty()) and "NO_COLOR" not in os.environ
        return self.coloured.format(record) if terminal else super().format(record)


def quiet_torchrl_logger(environ: Mapping[str, str] = os.environ) -> logging.Logger:
    """TorchRL's logger at ``WARNING`` unless ``RL_LOGGING_LEVEL`` is set, and its stream
    handlers' colour codes for terminals only. Idempotent; returns the logger."""
    logger = logging.getLogger(TORCHRL_LOGGER)
    if "RL_LOGGING_LEVEL" not in environ:
        logger.setLevel(logging.WARNING)
    for handler in logger.handlers:
        formatter = handler.formatter
        if isinstance(handler, logging.StreamHandler) and not isinstance(formatter, PlainUnlessTerminal):
            handler.setFormatter(PlainUnlessTerminal(handler, formatter or logging.Formatter()))
    return logger


class _AfterTorchRLImport(importlib.abc.MetaPathFinder):
    """A finder first on ``sys.meta_path`` that finds nothing itself: for ``torchrl`` it takes
    the spec the other finders give and has its loader quiet the logger after TorchRL's module
    has run, then leaves ``sys.meta_path``."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != TORCHRL_LOGGER:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            run_module = spec.loader.exec_module

            def exec_module(module: ModuleType) -> None:
                run_module(module)
                quiet_torchrl_logger()

            spec.loader.exec_module = exec_module  # type: ignore[method-assign]  # this spec's loader only
        return spec


def quiet_torchrl_once_imported() -> None:
    """:func:`quiet_torchrl_logger` now if TorchRL is imported, else right after its import."""
    if TORCHRL_LOGGER in sys.modules:
        quiet_torchrl_logger()
    elif not any(isinstance(finder, _AfterTorchRLImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _AfterTorchRLImport())


# (where it comes from, the start of its text, why it is noise)
KNOWN_NOISE = (
    (
        "FutureWarning from torch's config module, when tensordict reads the flag",
        "torch._dynamo.config.inline_inbuilt_nn_modules is deprecated",
        "tensordict 0.14.3 reads a flag torch 2.14 keeps only to warn about (it is always True)",
    ),
    (
        "the torch.utils.cpp_extension logger, when Inductor imports it",
        "No CUDA runtime is found",
        "a CPU run on a machine with CUDA_HOME: nothing of CUDA is used",
    ),
)
CPP_EXTENSION_LOGGER = "torch.utils.cpp_extension"


class _DropStartingWith(logging.Filter):
    def __init__(self, start: str) -> None:
        super().__init__()
        self.start = start

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(self.start)


def quiet_known_noise() -> None:
    """Drops the lines of :data:`KNOWN_NOISE`, each by its own text and source. Idempotent."""
    (_, deprecated, _), (_, no_cuda, _) = KNOWN_NOISE
    warnings.filterwarnings("ignore", message=deprecated.replace(".", r"\."), category=FutureWarning)
    logger = logging.getLogger(CPP_EXTENSION_LOGGER)
    if not any(isinstance(f, _DropStartingWith) for f in logger.filters):
        logger.addFilter(_DropStartingWith(no_cuda))


def set_job_label(num: int | None) -> None:
    """Prefixes this process's console lines with ``[job num]`` (``None``: no prefix)."""
    _job["label"] = "" if num is None else f"[job {num}] "


def labelled(message: str) -> str:
    """``message`` with the running sweep job's label in front of each line."""
    label = _job["label"]
    return "\n".join(label + line for line in message.split("\n")) if label else message
