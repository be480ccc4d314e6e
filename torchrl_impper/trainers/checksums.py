"""A checkpoint that proves itself: every file's size and SHA-256, written last, checked first.

TorchRL's :class:`~torchrl.checkpoint.Checkpoint` publishes a complete folder by an atomic rename,
but loads whatever that folder holds later: a memmap cut short or a tensor file edited in place
loads without a word. :func:`write_checksums` adds ``checksums.json`` to a published checkpoint
(each file's path relative to the checkpoint, its size and its SHA-256, and a digest of that list,
so an edit of ``checksums.json`` itself is caught too), written into a hidden file and renamed
into place, as the last thing of a save. :func:`checksum_problem` says what does not match before
anything is loaded: a missing, extra, truncated or altered file, or no ``checksums.json`` at all
(a save stopped before its end, or a checkpoint of torchrl-impper 0.2.0 or earlier, which does
not load), which is never loaded unverified.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

CHECKSUMS = "checksums.json"  # in each checkpoint folder, written last
FORMAT = "torchrl_impper.checksums"
FORMAT_VERSION = 1
ALGORITHM = "sha256"


def _digest(path: Path) -> str:
    with path.open("rb") as file:
        return hashlib.file_digest(file, ALGORITHM).hexdigest()


def _list_digest(files: dict) -> str:
    return hashlib.new(ALGORITHM, json.dumps(files, sort_keys=True).encode()).hexdigest()


def _payload(checkpoint: Path) -> list[Path]:
    """Every file of the checkpoint but ``checksums.json`` (and its staged copy)."""
    return sorted(
        path
        for path in checkpoint.rglob("*")
        if path.is_file() and path.name not in (CHECKSUMS, f".{CHECKSUMS}.stage")
    )


def write_checksums(checkpoint: Path) -> Path:
    """Writes ``<checkpoint>/checksums.json`` for every file of the checkpoint folder; returns it."""
    checkpoint = Path(checkpoint)
    if not checkpoint.is_dir():
        raise ValueError(f"{checkpoint} is not a checkpoint folder (checksums cover folder checkpoints)")
    files = {
        path.relative_to(checkpoint).as_posix(): {"size": path.stat().st_size, ALGORITHM: _digest(path)}
        for path in _payload(checkpoint)
    }
    record = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "algorithm": ALGORITHM,
        "files": files,
        "digest": _list_digest(files),
    }
    staged = checkpoint / f".{CHECKSUMS}.stage"
    staged.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    os.replace(staged, checkpoint / CHECKSUMS)
    return checkpoint / CHECKSUMS


def checksum_problem(checkpoint: Path) -> str | None:
    """Why the files of ``checkpoint`` are not the ones its ``checksums.json`` lists (the first
    file that differs and how), or ``None`` when every file matches. Reads every file once."""
    checkpoint = Path(checkpoint)
    listing = checkpoint / CHECKSUMS
    if not listing.is_file():
        return (
            f"no {CHECKSUMS}, so its files cannot be verified: a save stopped before its end, or a "
            "checkpoint of torchrl-impper 0.2.0 or earlier (those do not load)"
        )
    try:
        record = json.loads(listing.read_text())
        files = record["files"]
        if record.get("format") != FORMAT or not isinstance(files, dict):
            raise ValueError(f"not a {FORMAT} file")
        if record.get("format_version") != FORMAT_VERSION or record.get("algorithm") != ALGORITHM:
            raise ValueError(
                f"format_version {record.get('format_version')!r} with {record.get('algorithm')!r}; "
                f"this version reads {FORMAT_VERSION} with {ALGORITHM!r}"
            )
        if record.get("digest") != _list_digest(files):
            raise ValueError("its file list does not match its own digest (edited)")
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as err:
        first = str(err).splitlines()[0] if str(err) else ""
        return f"{CHECKSUMS} does not read: {type(err).__name__}: {first}"
    present = {path.relative_to(checkpoint).as_posix(): path for path in _payload(checkpoint)}
    for name, expected in sorted(files.items()):
        path = present.pop(name, None)
        if path is None:
            return f"{name} is missing ({CHECKSUMS} lists it)"
        size = path.stat().st_size
        if size != expected["size"]:
            return f"{name} has {size:,} bytes, not the {expected['size']:,} it was saved with"
        if _digest(path) != expected[ALGORITHM]:
            return f"{name} does not match its {ALGORITHM} (altered since it was saved)"
    if present:
        return f"{min(present)} is not among the files saved ({CHECKSUMS} does not list it)"
    return None
