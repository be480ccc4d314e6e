"""Checkpoints prove themselves (issue #33, item 1): each carries ``checksums.json`` (every file's
size and SHA-256), written last; ``resume=true`` verifies it before loading anything and skips a
checkpoint whose files do not match, naming the file and the reason, for the one before. Every kind
of file a checkpoint holds is damaged here: memmaps, a torch ``.pt`` file, a pickle, JSON that still
parses, TorchRL's manifest and ``checksums.json`` itself."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from tests.integration.helpers import compose_config
from tests.integration.test_resume import SHORT, train_in_process
from torchrl_impper.trainers.checksums import CHECKSUMS, checksum_problem
from torchrl_impper.trainers.run import Run

REPLAY = "components/0007-replay"
EDITED = re.escape("does not match its sha256 (altered since it was saved)")
RESIZED = r"has [\d,]+ bytes, not the [\d,]+ it was saved with"


@pytest.fixture(scope="module")
def stopped_at_400(tmp_path_factory) -> Path:
    """A run of 600 frames stopped at 400: checkpoints at 200 and 400, each with its checksums."""
    run_dir = tmp_path_factory.mktemp("stopped")
    train_in_process(run_dir, stop_at=400)
    return run_dir


def copy_of(run_dir: Path, tmp_path: Path) -> tuple[Path, Path, Path]:
    """A copy of the run; returns it, its older and its newer checkpoint."""
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    checkpoints = sorted((copy / "checkpoints").iterdir())
    assert [p.name for p in checkpoints] == ["checkpoint-000000000200", "checkpoint-000000000400"]
    return copy, *checkpoints


def resume(run_dir: Path) -> tuple[Path, Run]:
    trainer = Run(compose_config(*SHORT, "resume=true"), run_dir)
    try:
        return trainer.resume(), trainer
    finally:
        trainer.close()


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def flip_last_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))


def edit_json(path: Path) -> None:
    """An edit that still parses (so only a checksum can catch it)."""
    record = json.loads(path.read_text())
    record["edited"] = True
    path.write_text(json.dumps(record))


def test_every_checkpoint_carries_checksums_and_verifies(stopped_at_400):
    for checkpoint in sorted((stopped_at_400 / "checkpoints").iterdir()):
        listed = json.loads((checkpoint / CHECKSUMS).read_text())["files"]
        files = sorted(p.relative_to(checkpoint).as_posix() for p in checkpoint.rglob("*") if p.is_file())
        assert sorted(listed) == [f for f in files if f != CHECKSUMS]
        assert {Path(f).suffix for f in listed} >= {".memmap", ".pt", ".pkl", ".json"}
        assert checksum_problem(checkpoint) is None


@pytest.mark.parametrize(
    ("file", "damage", "reason"),
    [
        (
            f"{REPLAY}/storage/observation.memmap",
            truncate,
            re.escape("has 2,400 bytes, not the 4,800 it was saved with"),
        ),
        (f"{REPLAY}/storage/observation.memmap", flip_last_byte, EDITED),
        (f"{REPLAY}/sampler/sumtree.memmap", flip_last_byte, EDITED),
        ("components/0004-loss/state/tensor_00000002.memmap", flip_last_byte, EDITED),
        (f"{REPLAY}/sampler/impper_sampler.pt", flip_last_byte, EDITED),
        (f"{REPLAY}/prefetch.pkl", truncate, RESIZED),
        (f"{REPLAY}/writer/metadata.json", edit_json, RESIZED),
        ("components/0009-schedule/state.json", edit_json, RESIZED),
        ("manifest.json", edit_json, RESIZED),
    ],
    ids=[
        "truncated-memmap",
        "edited-memmap",
        "edited-sum-tree",
        "edited-network",
        "edited-pt",
        "truncated-pickle",
        "edited-writer-json",
        "edited-schedule-json",
        "edited-torchrl-manifest",
    ],
)
def test_a_damaged_file_is_named_and_the_checkpoint_before_is_used(
    file, damage, reason, stopped_at_400, tmp_path, capsys
):
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    damage(latest / file)
    capsys.readouterr()
    path, trainer = resume(run_dir)
    out = capsys.readouterr().out
    assert re.search(rf"resume: skipped {re.escape(str(latest))} \({re.escape(file)} {reason}\)", out), out
    assert path == older and trainer.counters.frames == 200
    assert f"resume: continuing from {older} (200 frames)" in out


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (truncate, f"{CHECKSUMS} does not read: JSONDecodeError"),
        (edit_json, f"{CHECKSUMS} does not read: ValueError: its file list does not match its own digest"),
    ],
    ids=["truncated", "edited"],
)
def test_damaged_checksums_are_caught(damage, reason, stopped_at_400, tmp_path, capsys):
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    listing = latest / CHECKSUMS
    if damage is edit_json:  # an edit that keeps it well formed: one file's size changed
        record = json.loads(listing.read_text())
        record["files"][f"{REPLAY}/storage/observation.memmap"]["size"] = 1_000
        listing.write_text(json.dumps(record))
    else:
        damage(listing)
    capsys.readouterr()
    path, _ = resume(run_dir)
    assert f"resume: skipped {latest} ({reason}" in capsys.readouterr().out
    assert path == older


def test_a_missing_or_an_extra_file_is_caught(stopped_at_400, tmp_path, capsys):
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    (older / REPLAY / "storage" / "stray.memmap").write_bytes(b"\x00" * 8)
    (latest / REPLAY / "storage" / "observation.memmap").unlink()
    capsys.readouterr()
    with pytest.raises(FileNotFoundError, match="no checkpoint in .* loads") as raised:
        resume(run_dir)
    out = capsys.readouterr().out
    assert f"({REPLAY}/storage/observation.memmap is missing ({CHECKSUMS} lists it))" in out
    assert f"({REPLAY}/storage/stray.memmap is not among the files saved" in out
    assert "checkpoint-000000000200 (" in str(raised.value) and "checkpoint-000000000400 (" in str(
        raised.value
    )


@pytest.mark.slow
def test_a_checkpoint_without_checksums_is_refused(stopped_at_400, tmp_path, capsys):
    """A save stopped before its checksums, or what torchrl-impper 0.2.0 wrote (no checksums.json),
    is not loaded unverified, and the run folder is left as it was."""
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    for checkpoint in (older, latest):
        (checkpoint / CHECKSUMS).unlink()
    before = sorted(p.relative_to(run_dir) for p in run_dir.rglob("*"))
    capsys.readouterr()
    with pytest.raises(FileNotFoundError) as raised:
        resume(run_dir)
    message = str(raised.value)
    assert message.startswith(f"resume=true but no checkpoint in {run_dir / 'checkpoints'} loads: ")
    assert f"no {CHECKSUMS}, so its files cannot be verified" in message
    assert "torchrl-impper 0.2.0 or earlier (those do not load)" in message
    assert sorted(p.relative_to(run_dir) for p in run_dir.rglob("*")) == before


def test_a_resumed_run_leaves_its_checkpoints_verifiable(stopped_at_400, tmp_path):
    """Loading a checkpoint does not write into it (the memmaps are detached from it): after the
    run continues to its end, every checkpoint kept still matches its checksums."""
    run_dir, _, _ = copy_of(stopped_at_400, tmp_path)
    trainer = train_in_process(run_dir, "resume=true")
    assert trainer.counters.frames == 600
    kept = sorted((run_dir / "checkpoints").iterdir())
    assert [p.name for p in kept] == ["checkpoint-000000000400", "checkpoint-000000000600"]
    assert all(checksum_problem(p) is None for p in kept)
