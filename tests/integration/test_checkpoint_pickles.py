"""A checkpoint cannot run code (issue #50): a real run's newest checkpoint is rewritten, one kind of
file at a time, to carry a pickle that creates a marker file when it is unpickled, and its
``checksums.json`` is rewritten to match (whoever writes a run folder writes its checksums too).
``resume=true`` refuses that checkpoint before anything of it loads (or, for the pickled env
state of torchrl-impper 0.2, which is never read, when that component loads), names the file,
continues from the clean checkpoint before it, and the marker never appears. With
``checkpoint.trust_pickle=true`` the file pickles do load: the payloads are live, the refusal is
what kept them from running; the pickled env state is refused even then."""

from __future__ import annotations

import pickle
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import NonTensorData, TensorDict
from torchrl.checkpoint import StateDictCheckpointAdapter

from tests.integration.helpers import compose_config
from tests.integration.test_checkpoint_manifest import REPLAY, copy_of
from tests.integration.test_resume import SHORT, train_in_process
from torchrl_impper.trainers.checksums import write_checksums
from torchrl_impper.trainers.resume import resumed_config
from torchrl_impper.trainers.run import Run

pytestmark = pytest.mark.slow  # a module fixture that trains, then a resume per case
PICKLED = "env_carrier_trajectories"  # the key torchrl-impper 0.2 saved its pickled env state under


class WritesMarker:
    """Unpickled, it calls ``open(marker, "w")``: the marker file appears."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def torch_file(path: Path, payload: WritesMarker) -> None:
    torch.save({"state": payload}, path)


def plain_pickle(path: Path, payload: WritesMarker) -> None:
    path.write_bytes(pickle.dumps(payload))


def object_array(path: Path, payload: WritesMarker) -> None:
    np.save(path, np.array([payload], dtype=object), allow_pickle=True)


def pickled_field(path: Path, payload: WritesMarker) -> None:
    """The TensorDict memmap folder ``path`` rewritten with a non-tensor field that tensordict
    pickles (``<field>/other.pickle``) and unpickles on load."""
    state = TensorDict.load_memmap(path).clone()
    state["field"] = NonTensorData(payload)
    shutil.rmtree(path)
    state.memmap(path)


def pickled_env(path: Path, payload: WritesMarker | None) -> None:
    """The env-state component as torchrl-impper 0.2 wrote it (the env object pickled into its
    state; ``None`` for an env that did not pickle), by TorchRL's own state-dict adapter."""

    class Legacy:
        def state_dict(self) -> dict:
            return {PICKLED: None if payload is None else pickle.dumps(payload)}

    shutil.rmtree(path)
    StateDictCheckpointAdapter().save(Legacy(), path, args=(), kwargs={})


def pickle_bytes(path: Path, payload: WritesMarker) -> None:
    """A memmap's bytes replaced by a pickle's (cut or padded to its size)."""
    size = path.stat().st_size
    path.write_bytes(pickle.dumps(payload)[:size].ljust(size, b"\x00"))


# what is rewritten (relative to the checkpoint), and how
CASES: dict[str, tuple[str, Callable[[Path, WritesMarker], None]]] = {
    "sampler-pt": (f"{REPLAY}/sampler/impper_sampler.pt", torch_file),
    "prefetch-pkl": (f"{REPLAY}/prefetch.pkl", plain_pickle),
    "torchrl-transform-t": (f"{REPLAY}/transform.t", torch_file),
    "torchrl-state-pt": ("components/0009-schedule/state.pt", torch_file),
    "frames-npy": (f"{REPLAY}/storage/frames.npy", object_array),
    "tensordict-field": ("components/0004-loss/state", pickled_field),
    "env-state": ("components/0003-env_state", pickled_env),
}
# the file the refusal names, where it is not the one rewritten
NAMED = {
    "tensordict-field": "components/0004-loss/state/field/other.pickle",
    "env-state": "'env_state': its env state is not one this version writes",
}


@pytest.fixture(scope="module")
def stopped_at_400(tmp_path_factory) -> Path:
    """A run of 600 frames stopped at 400: clean checkpoints at 200 and 400."""
    run_dir = tmp_path_factory.mktemp("stopped")
    train_in_process(run_dir, stop_at=400)
    return run_dir


def resume(run_dir: Path, *extra: str) -> tuple[Path, Run]:
    trainer = Run(compose_config(*SHORT, "resume=true", *extra), run_dir)
    try:
        return trainer.resume(), trainer
    finally:
        trainer.close()


def crafted(run_dir: Path, checkpoint: Path, case: str) -> Path:
    """Rewrites the file of ``case`` in ``checkpoint`` with the payload and the checksums to match;
    returns the marker the payload would create."""
    marker = run_dir.parent / "marker"
    target, write = CASES[case]
    write(checkpoint / target, WritesMarker(marker))
    write_checksums(checkpoint)
    assert not marker.exists()
    return marker


def test_the_payload_runs_code_when_unpickled(tmp_path):
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(WritesMarker(marker)))
    assert marker.exists()


@pytest.mark.parametrize("case", list(CASES))
def test_a_checkpoint_carrying_a_pickle_is_refused_and_the_one_before_is_used(
    case, stopped_at_400, tmp_path, capsys
):
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    marker = crafted(run_dir, latest, case)
    capsys.readouterr()
    path, trainer = resume(run_dir)
    out = capsys.readouterr().out
    assert not marker.exists()
    (skipped,) = [line for line in out.splitlines() if line.startswith("resume: skipped")]
    assert skipped.startswith(f"resume: skipped {latest} (") and NAMED.get(case, CASES[case][0]) in skipped, (
        out
    )
    if case != "env-state":  # refused whatever the option says
        assert "checkpoint.trust_pickle=true" in skipped
    assert path == older and trainer.counters.frames == 200
    assert f"resume: continuing from {older} (200 frames)" in out


def test_with_every_checkpoint_carrying_one_nothing_loads_and_nothing_runs(stopped_at_400, tmp_path):
    run_dir, older, latest = copy_of(stopped_at_400, tmp_path)
    marker = crafted(run_dir, older, "prefetch-pkl")
    crafted(run_dir, latest, "sampler-pt")
    with pytest.raises(FileNotFoundError, match="no checkpoint in .* loads") as raised:
        resume(run_dir)
    refused = f"{REPLAY}/prefetch.pkl holds more than data (a pickle of the global io.open)"  # open's home
    assert refused in str(raised.value)
    assert not marker.exists()


def test_a_memmap_is_read_as_numbers_whatever_its_bytes(stopped_at_400, tmp_path):
    """A memmap holds raw numbers (its shape and dtype are in the JSON beside it): pickle bytes in
    one are loaded as numbers, never unpickled."""
    run_dir, _, latest = copy_of(stopped_at_400, tmp_path)
    marker = run_dir.parent / "marker"
    pickle_bytes(latest / "components/0004-loss/state/tensor_00000000.memmap", WritesMarker(marker))
    write_checksums(latest)
    path, _ = resume(run_dir)
    assert path == latest and not marker.exists()


@pytest.mark.parametrize(("case", "runs"), [("prefetch-pkl", True), ("env-state", False)])
def test_trust_pickle_loads_file_pickles_and_never_the_env_state_of_0_2(
    case, runs, stopped_at_400, tmp_path, capsys
):
    """``checkpoint.trust_pickle=true`` (a run folder its user trusts): a file's pickles load, so
    that payload runs (and, not being a run's state, fails to load after); torchrl-impper 0.2's
    pickled env state is not read at all (checkpoints of 0.2.0 and earlier do not load)."""
    run_dir, _, latest = copy_of(stopped_at_400, tmp_path)
    marker = crafted(run_dir, latest, case)
    resume(run_dir, "checkpoint.trust_pickle=true")
    assert marker.exists() == runs
    assert re.search(rf"resume: skipped {re.escape(str(latest))} \(", capsys.readouterr().out)


def test_trust_pickle_may_be_given_with_resume(tmp_path):
    """It changes how a checkpoint loads, not what the run computes: the command line's resume
    takes it, and the run continues under its own config with it set."""
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(compose_config(*SHORT), tmp_path / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(SHORT), tmp_path / ".hydra" / "overrides.yaml")
    given = ["checkpoint.trust_pickle=true"]
    restored, changed = resumed_config(tmp_path, given, lambda overrides: compose_config(*overrides))
    assert restored.checkpoint.trust_pickle is True and changed == ["checkpoint.trust_pickle=True"]
    assert restored.resume is True
