"""A replay component's state file, read as data: ``torch.load(weights_only=True)`` with the numpy
globals its arrays need allowed by name, and nothing else.

The samplers (``impper_sampler.pt``, ``rank_sampler.pt``) and the frame memory (``aside.pt``)
write their state with ``torch.save``: dicts of numbers, strings, tensors and numpy arrays. A
checkpoint may come from anyone (docs/training.md, "What a checkpoint holds"), and a pickle can run
code while it loads, so :func:`load_state` reads them with torch's weights-only unpickler, which
builds tensors and plain containers only, plus :data:`SAFE_GLOBALS`: what a numpy array of numbers
is rebuilt from (numpy's ``_reconstruct``, ``ndarray``, ``dtype`` and the numeric dtype classes)
and ``bytes`` (an empty array's data under torch's pickle protocol 2). A file that names any other
global is refused before anything of it is built.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

#: what torch's weights-only unpickler may build besides tensors and plain containers
SAFE_GLOBALS: tuple[Any, ...] = (
    np.zeros(0).__reduce__()[0],  # numpy's _reconstruct (numpy._core.multiarray in numpy 2)
    np.ndarray,
    np.dtype,
    bytes,
    *sorted({type(np.dtype(code)) for code in "?bBhHiIlLqQefd"}, key=str),  # bool, ints, floats
)


class NotData(pickle.UnpicklingError):
    """A file that holds more than data, so it is not loaded: ``path``, and ``reason`` (what in it
    is not data)."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path} holds more than tensors and plain data ({reason}), so it is not loaded")
        self.path, self.reason = path, reason


def load_state(path: str | Path) -> Any:
    """``torch.load(path, weights_only=True)`` with :data:`SAFE_GLOBALS` allowed. Raises
    :class:`NotData` (one line, naming the file and what torch refused) for a file that holds more
    than tensors, numpy arrays of numbers and plain data."""
    try:
        with torch.serialization.safe_globals(list(SAFE_GLOBALS)):
            return torch.load(path, weights_only=True)
    except pickle.UnpicklingError as err:
        raise NotData(path, refused(err)) from None


# torch's explanation around the refusal: how to load the file anyway, where its docs are
_BOILERPLATE = ("Weights only load failed", "Check the documentation", "Please file an issue", "(1)", "(2)")


def refused(err: pickle.UnpicklingError) -> str:
    """The line of torch's weights-only refusal that says what it refused (``Trying to load
    unsupported GLOBAL posix.system ...``), without the advice around it."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    found = [line for line in lines if not line.startswith(_BOILERPLATE)]
    return (found or lines or [type(err).__name__])[0].removeprefix("WeightsUnpickler error:").strip()
