"""``FrameStorage`` rebuilds, bit for bit, the stacks today's env-side ``CatFrames`` writes.

The data are real: ALE Breakout frames through the project's ``make_env`` (``NoopResetEnv``,
``EndOfLifeTransform``, ``GrayScale``, ``Resize``, ``QuantizeFrames``, ``CatFrames(4)``), and
MinAtar grids. The reference is the same batches written into
TorchRL's ``LazyTensorStorage`` (the float memory): after every write, every slot of the frame
memory must equal it, for pixels and next pixels. The data are checked to hold every case: episode
starts, life losses, terminal and truncated steps, the circular overwrite, several envs
time-major, and n-step transitions.
"""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.envs import MultiStepTransform

from tests.integration.helpers import CONFIGS
from torchrl_impper.envs import make_env
from torchrl_impper.replay import FrameStorage, ImpPERSampler, TimestampWriter, sweep_td_error
from torchrl_impper.trainers.config import EnvConfig

STEPS = 400  # agent steps per Breakout env (about 2 s each)
BATCH = 20


def env_config(name: str, **overrides):
    cfg = OmegaConf.merge(OmegaConf.structured(EnvConfig), OmegaConf.load(CONFIGS / "env" / f"{name}.yaml"))
    return OmegaConf.merge(cfg, overrides)


def collect(cfg, *, seed: int, num_envs: int = 1, steps: int = STEPS) -> list[TensorDict]:
    torch.manual_seed(seed)  # the collector's random actions
    env = make_env(cfg, seed=seed, num_envs=num_envs)
    collector = Collector(
        env,
        None,
        frames_per_batch=BATCH * num_envs,
        total_frames=steps * num_envs,
        auto_register_policy_transforms=False,
    )
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    return batches


@pytest.fixture(scope="module")
def breakout():
    """Two Breakout streams: full episodes (life losses, terminals) and 50-step ones (truncations)."""
    return {
        "full": collect(env_config("breakout"), seed=0),
        "truncated": collect(env_config("breakout", max_episode_steps=50), seed=1),
    }


@pytest.fixture(scope="module")
def minatar():
    """Two MinAtar Breakout streams, time-major (``num_envs > 1`` cannot spawn MinAtar's or ALE's
    gymnasium ids in this project yet, so two single envs make the ``[2, T]`` batches)."""
    cfg = env_config("minatar_breakout")
    return time_major(collect(cfg, seed=0, steps=300), collect(cfg, seed=1, steps=300))


def buffers(capacity: int, n_steps: int, **frames):
    def buffer(storage):
        transform = MultiStepTransform(n_steps=n_steps, gamma=0.99) if n_steps > 1 else None
        return TensorDictReplayBuffer(
            storage=storage, writer=TimestampWriter(), transform=transform, batch_size=8
        )

    return buffer(LazyTensorStorage(capacity)), buffer(FrameStorage(capacity, n_steps=n_steps, **frames))


def assert_same_memory(reference, memory, key):
    assert len(reference) == len(memory)
    index = torch.arange(len(memory))
    want, got = reference.storage.get(index), memory.storage.get(index)
    for name in (key, ("next", key)):
        assert got[name].dtype == want[name].dtype and torch.equal(got[name], want[name]), name
    assert torch.equal(got["timestamp"], want["timestamp"])


def replay(batches, *, capacity, n_steps, key="pixels", **frames):
    reference, memory = buffers(capacity, n_steps, key=key, **frames)
    for batch in batches:
        reference.extend(batch.clone())
        memory.extend(batch.clone())
        if len(memory):
            assert_same_memory(reference, memory, key)
    return reference, memory


def cases(batches) -> dict[str, int]:
    data = torch.cat([b.reshape(-1) for b in batches])
    nxt = data["next"]
    return {
        "starts": int((data["step_count"] == 0).sum()),
        "life_losses": int((nxt["end-of-life"] & ~nxt["done"]).sum()) if "end-of-life" in nxt.keys() else 0,
        "terminal": int(nxt["terminated"].sum()),
        "truncated": int(nxt["truncated"].sum()),
    }


def time_major(first, second):
    """Two single-env streams as one ``[2, T]`` batch per step, the layout ``num_envs=2`` gives."""
    return [torch.stack([a, b]) for a, b in zip(first, second, strict=True)]


@pytest.mark.slow
@pytest.mark.parametrize("n_steps", [1, 3])
def test_one_breakout_env_with_starts_life_losses_terminals_and_the_wrap(breakout, n_steps):
    found = cases(breakout["full"])
    assert found["starts"] >= 2 and found["life_losses"] >= 4 and found["terminal"] >= 1, found
    _, memory = replay(breakout["full"], capacity=64, n_steps=n_steps)
    assert memory.writer.clock > 64 * 5  # the memory wrapped several times


def test_truncated_episodes(breakout):
    found = cases(breakout["truncated"])
    assert found["truncated"] >= 5 and found["terminal"] == 0, found
    replay(breakout["truncated"], capacity=64, n_steps=1)


@pytest.mark.parametrize("n_steps", [1, 3])
def test_two_envs_written_time_major(breakout, n_steps):
    batches = time_major(breakout["full"], breakout["truncated"])
    _, memory = replay(batches, capacity=128, n_steps=n_steps, num_envs=2)
    # the two streams interleave slot by slot: each frame is kept once, the first frames of an
    # episode (n per start) aside
    starts = cases(batches)["starts"]
    side = sum(len(frames) for frames in memory.storage._side.values())
    assert side <= n_steps * starts


@pytest.mark.parametrize("n_steps", [1, 2])
def test_minatar_grids_of_two_envs(minatar, n_steps):
    assert cases(minatar)["terminal"] >= 2
    _, memory = replay(
        minatar, capacity=100, n_steps=n_steps, key="observation", frames_per_stack=1, scale=1.0, num_envs=2
    )
    assert memory.storage.get(0)["observation"].shape == (4, 10, 10)


def test_writes_that_break_the_links_still_rebuild_exactly(breakout):
    """Two streams written as separate extends (interleaved Ray workers): the neighbour slot is
    the other stream's, every check fails over to frames kept aside, and the rebuild stays exact."""
    batches = [b for pair in zip(breakout["full"][:8], breakout["truncated"][:8], strict=True) for b in pair]
    _, memory = replay(batches, capacity=200, n_steps=1)
    assert len(memory.storage._side) > 8  # every batch start kept its own history


@pytest.mark.parametrize("sampler", [None, "per", "impper"])
def test_samples_carry_the_rebuilt_stacks_under_each_sampler(breakout, sampler):
    def make(storage):
        samplers = {
            None: None,
            "per": PrioritizedSampler(64, alpha=0.6, beta=0.4),
            "impper": ImpPERSampler(64, alpha=0.6, beta=0.4),
        }
        return TensorDictReplayBuffer(
            storage=storage,
            sampler=samplers[sampler],
            writer=TimestampWriter(),
            batch_size=16,
            generator=torch.Generator().manual_seed(0),
        )

    reference, memory = make(LazyTensorStorage(64)), make(FrameStorage(64))
    for batch in breakout["full"][:6]:
        reference.extend(batch.clone())
        memory.extend(batch.clone())
    want, got = reference.sample(), memory.sample()
    assert torch.equal(want["index"], got["index"])
    assert torch.equal(want["pixels"], got["pixels"]) and torch.equal(
        want["next", "pixels"], got["next", "pixels"]
    )


def test_sweeps_read_the_same_stacks(breakout):
    """A sweep (whole memory, or the slots of a sub-sampled one) sees what the float memory holds."""
    reference, memory = replay(breakout["full"], capacity=64, n_steps=1)

    def td_error(batch):  # any function of both stacks
        return batch["pixels"].mean((1, 2, 3)) - 0.99 * batch["next", "pixels"].amax((1, 2, 3))

    for index in (None, torch.tensor([0, 5, 6, 31, 32, 63])):
        want = sweep_td_error(reference, td_error, batch_size=16, index=index)
        assert torch.equal(sweep_td_error(memory, td_error, batch_size=16, index=index), want)


def test_the_memory_keeps_one_frame_a_slot(breakout):
    _, memory = replay(breakout["full"], capacity=64, n_steps=1)
    storage = memory.storage
    frame = 84 * 84
    # 64 slots, the reset frame of each episode still referenced, and H * E = 4 overwritten frames
    assert storage.frame_bytes() <= frame * (64 + len(storage._side) + 4)
    assert len(storage._side) <= 2


# --------------------------------------------------------------------- checkpoints
def test_a_checkpoint_holds_the_filled_part_and_resumes_exactly(breakout, tmp_path):
    batches = breakout["full"]
    straight = buffers(256, 3)[1]
    for batch in batches:
        straight.extend(batch.clone())
    stopped = buffers(256, 3)[1]
    for batch in batches[:4]:  # 80 of 256 slots filled
        stopped.extend(batch.clone())
    stopped.dumps(tmp_path / "early")
    frames_file = tmp_path / "early" / "storage" / "frames.npy"
    assert frames_file.stat().st_size < 81 * 84 * 84 + 1024  # the 80 filled slots only (n=3 holds 3 back)
    resumed = buffers(256, 3)[1]
    resumed.loads(tmp_path / "early")
    resumed.transform[0]._buffer = stopped.transform[
        0
    ]._buffer  # the pending n-step frames (trainer: PendingFrames)
    for batch in batches[4:]:
        resumed.extend(batch.clone())
    assert_same_memory(straight, resumed, "pixels")
    state = resumed.storage.state_dict()
    again = FrameStorage(256, n_steps=3)
    again.load_state_dict(state)
    index = torch.arange(len(again))
    assert torch.equal(again.get(index)["next", "pixels"], resumed.storage.get(index)["next", "pixels"])


def test_loading_into_a_differently_built_storage_is_refused(breakout, tmp_path):
    memory = buffers(64, 1)[1]
    memory.extend(breakout["full"][0].clone())
    memory.storage.dumps(tmp_path / "storage")
    other = FrameStorage(64, n_steps=3)
    with pytest.raises(ValueError, match=r"n_steps.*\(1, 3\).*checkpoint's settings"):
        other.loads(tmp_path / "storage")
    assert len(other) == 0


# --------------------------------------------------------------------- bad input
def snapshot(memory):
    return len(memory), memory.storage._written, memory.storage.get(torch.arange(len(memory)))


@pytest.mark.parametrize(
    ("spoil", "error", "message"),
    [
        (
            lambda b: b.set("pixels", b["pixels"] + 1e-3),
            ValueError,
            r"'pixels'.*not u / 255.*QuantizeFrames.*memory=float",
        ),
        (lambda b: b.exclude("step_count"), KeyError, r"needs 'step_count'.*StepCounter"),
        (
            lambda b: b.set("pixels", b["pixels"][:, :3]),
            ValueError,
            r"shape \(20, 3, 84, 84\).*frames_per_stack=4",
        ),
    ],
)
def test_bad_input_names_the_value_and_the_fix_and_leaves_the_buffer_unchanged(
    breakout, spoil, error, message
):
    memory = buffers(64, 1)[1]
    memory.extend(breakout["full"][0].clone())
    before = snapshot(memory)
    with pytest.raises(error, match=message):
        memory.storage.set(torch.arange(20, 40), spoil(breakout["full"][1].clone()))
    after = snapshot(memory)
    assert before[:2] == after[:2] and (before[2] == after[2]).all()


def test_out_of_order_writes_and_item_assignment_are_refused(breakout):
    storage = FrameStorage(64)
    batch = breakout["full"][0].clone()
    with pytest.raises(ValueError, match=r"not the round-robin slots.*RoundRobinWriter"):
        storage.set(torch.arange(5, 25), batch)
    with pytest.raises(NotImplementedError, match="round-robin order only"):
        storage[torch.arange(20)] = batch
    with pytest.raises(ValueError, match=r"num_envs must be an integer >= 1, got num_envs=0"):
        FrameStorage(64, num_envs=0)
    assert len(storage) == 0


def test_a_checkpoint_of_the_first_format_and_too_long_references_are_refused(tmp_path):
    frames = torch.randint(0, 256, (5, 1, 2, 2), dtype=torch.uint8)  # f_0 .. f_4

    def stack(ts):
        return torch.cat([frames[max(t, 0)] for t in ts]).div(255)

    steps = TensorDict(
        pixels=torch.stack([stack(range(t - 3, t + 1)) for t in range(4)]),
        next=TensorDict(pixels=torch.stack([stack(range(t - 2, t + 2)) for t in range(4)])),
        step_count=torch.arange(4),
        batch_size=[4],
    )
    memory = TensorDictReplayBuffer(storage=FrameStorage(8), writer=TimestampWriter())
    memory.extend(steps)
    memory.storage.dumps(tmp_path / "storage")
    layout = tmp_path / "storage" / "frame_storage.json"
    layout.write_text(layout.read_text().replace('"format": 2, ', ""))  # as 0.2.0 wrote it
    with pytest.raises(ValueError, match=r"format 1.*reads format 2.*version that saved it"):
        FrameStorage(8).loads(tmp_path / "storage")
    with pytest.raises(ValueError, match=r"n_steps=126 with frames_per_stack=4.*at most 127"):
        FrameStorage(8, n_steps=126)
