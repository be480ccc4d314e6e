"""Every file of a checkpoint holds data, checked by its kind before anything of it loads.

``checksums.json`` (:mod:`~torchrl_impper.trainers.checksums`) proves that a checkpoint's files
are the ones its writer saved, not who the writer was: whoever writes a run folder writes its
checksums too. A pickle can run code while it loads, so before ``resume=true`` loads a checkpoint
:func:`pickle_problem` reads each of its files by kind (:data:`KINDS`) and refuses the first that
holds more than data, naming it:

* ``.memmap`` (raw tensor bytes, their shape and dtype in the ``meta.json`` beside them) and
  ``.json`` (manifests, state schemas, metadata) cannot run anything;
* ``.npy`` (the frame memory's tables) must not be of an object dtype, which only pickle reads;
* ``.pt`` and ``.t`` (``torch.save`` files: the samplers' and the frame memory's state, TorchRL's
  buffer transforms) must load with ``weights_only=True``
  (:func:`~torchrl_impper.replay.state_file.load_state`): tensors, numpy arrays of numbers and
  plain containers only, whoever loads them afterwards;
* ``.pkl`` and ``.pickle`` (TorchRL's prefetch queue, tensordict's non-tensor fields, which they
  read with plain ``pickle``) must unpickle without naming a single global: then they can only
  build containers, numbers, strings and bytes.

A file of any other kind is refused too. A file too garbled to parse as its kind is left to its
loader, which fails on it the same way before any global could be named (the checksums catch a
file damaged since its save). ``checkpoint.trust_pickle=true`` skips this check, for a run folder
its user trusts (one whose files TorchRL or tensordict wrote with objects pickled).
"""

from __future__ import annotations

import io
import pickle
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from torchrl_impper.replay.state_file import NotData, load_state


class _NoGlobals(pickle.Unpickler):
    """An unpickler that resolves no global and no persistent id: what it builds is plain data."""

    def __init__(self, path: Path) -> None:
        super().__init__(io.BytesIO(path.read_bytes()))
        self.path = path

    def find_class(self, module: str, name: str) -> type:
        raise NotData(self.path, f"a pickle of the global {module}.{name}")

    def persistent_load(self, pid: object) -> object:
        raise NotData(self.path, f"a pickle of the persistent id {pid!r}")


def _nothing(path: Path) -> None:
    """A kind of file that holds bytes or JSON: nothing in it runs."""


def _plain_pickle(path: Path) -> None:
    _NoGlobals(path).load()


def _numbers_array(path: Path) -> None:
    with path.open("rb") as file:
        version = np.lib.format.read_magic(file)
        header = (
            np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        )
        _, _, dtype = header(file)
    if dtype.hasobject:
        raise NotData(path, f"an array of dtype {dtype}, which only pickle reads")


def _torch_file(path: Path) -> None:
    if not zipfile.is_zipfile(path):  # torch.save's legacy format, or not torch's at all
        raise NotData(path, "not a torch.save zip file, which is all torch and TorchRL write")
    load_state(path)


#: a file's suffix -> its check, which raises when the file holds more than data
KINDS: dict[str, Callable[[Path], None]] = {
    ".memmap": _nothing,
    ".json": _nothing,
    ".npy": _numbers_array,
    ".pt": _torch_file,
    ".t": _torch_file,
    ".pkl": _plain_pickle,
    ".pickle": _plain_pickle,
}


def pickle_problem(checkpoint: Path) -> str | None:
    """Why a file of ``checkpoint`` is not loaded (the first one, named relative to the checkpoint),
    or ``None`` when every file holds data only (:data:`KINDS`)."""
    checkpoint = Path(checkpoint)
    for path in sorted(p for p in checkpoint.rglob("*") if p.is_file()):
        name = path.relative_to(checkpoint).as_posix()
        check = KINDS.get(path.suffix)
        if check is None:
            return (
                f"{name} is not a kind of file a checkpoint holds ({', '.join(KINDS)}), so it is not loaded"
            )
        try:
            check(path)
        except NotData as err:
            return f"{name} holds more than data ({err.reason}), so it is not loaded{TRUST}"
        except Exception:  # garbled: its loader fails on it the same way, before any global is named
            continue
    return None


TRUST = "; resume with checkpoint.trust_pickle=true only if you trust where this run folder came from"
