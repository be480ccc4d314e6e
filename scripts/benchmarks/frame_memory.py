"""What the frame memory (``replay.memory=frames``) costs against the float memory (issue #21).

Three parts, each writing ``results/frame_memory/frame_memory_<part>.json`` (machine, versions, commit,
load average included; see docs/benchmarks.md, "The frame memory"):

* ``sizes``: bytes per transition of the storage and of its checkpoint on disk, Pong
  (``experiment=paper_atari``) and MinAtar Breakout, float and frames, with the memory the trainer
  builds, filled by its own collector (random play). Load-independent.
* ``timing``: ``rb.sample(32)``, a sweep (Nature CNN, Imp-PER's ``td_error``) and a 4-item write
  on a float and a frame memory holding the same synthetic Pong-shaped frames, one after the other
  in one process, medians of ``--repeats``.
* ``write``: the 4-item write and ``rb.sample()`` of the float memory, the frame memory and
  (``--before REV``) the frame memory of commit ``REV``, interleaved call by call in one process
  so that the machine's load falls on all of them alike; medians.
* ``peak``: peak RSS growth per transition over a run, final checkpoint included, as a new user
  measures it: two ``impper-train experiment=paper_atari env=pong`` runs of 6,000 random-play
  frames under ``/usr/bin/time -v`` that differ only in ``replay.capacity`` (1,000 and 6,000);
  the difference of their maximum RSS over the 5,000 extra items. For both memories.
* ``full``: a 1e6-slot Pong memory (the paper's) filled with synthetic ``uint8`` frames of the real
  shape through ``rb.extend`` (:func:`fast_fill`); RSS, ``rb.sample(32)`` and one sub-sampled sweep
  (``sweep_fraction=0.01``).
* ``dumps``: the peak RSS a checkpoint write adds: a ``--capacity``-slot Pong memory filled as in
  ``full``, the peak reset (``/proc/self/clear_refs``), then ``rb.dumps``; the growth of
  ``VmHWM`` per transition and against the memory's bytes.
* ``shortened``: ``impper-train experiment=paper_atari env=pong replay=impper`` end to end with
  the budget cut to 2e5 agent steps (:data:`SHORTENED`: K, D and the warm-up scaled so that 5
  sweeps happen) into ``--run-dir``, then its summary from the run's own logs: RSS at every
  logging step, peak RSS, the sweeps, the evaluations, the checkpoint on disk. A ``--run-dir``
  that already holds this run, finished, is summarised without running it again.

::

    python scripts/benchmarks/frame_memory.py sizes --frames 1000
    python scripts/benchmarks/frame_memory.py timing --capacity 20000 --repeats 5
    python scripts/benchmarks/frame_memory.py write --capacity 4000 --before cb76908
    python scripts/benchmarks/frame_memory.py peak --frames 6000
    python scripts/benchmarks/frame_memory.py full --capacity 1000000
    python scripts/benchmarks/frame_memory.py dumps --capacity 200000
    python scripts/benchmarks/frame_memory.py shortened --run-dir runs/atari_shortened
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import torch
from omegaconf import OmegaConf

from torchrl_impper._torchrl_compat import storage_data
from torchrl_impper.analysis.machine import environment, maximum_rss, rss_bytes
from torchrl_impper.analysis.runs import read_scalars
from torchrl_impper.replay import FrameStorage
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.config import validate

RESULTS = Path(__file__).resolve().parents[2] / "results" / "frame_memory"
WRITES = 100  # timing: 4-transition writes timed (the fill's last chunk)
PONG = ["experiment=paper_atari", "env=pong", "replay=impper", "progress=false"]
# issue #21's end-to-end run: 2e5 agent steps with the paper's memory (1e6 slots), K = 1e4 and
# D = 1e3 gradient steps (the paper's 1e5 and 1e4 over 10; one gradient step per 4 agent steps,
# so a sweep every 4e4 agent steps: 5 sweeps), a 2e4-step warm-up, sweeps of 10% of the memory
SHORTENED = [
    *PONG,
    "seed=0",
    "collector.total_frames=200000",
    "collector.init_random_frames=20000",
    "replay.refit_every=10000",
    "replay.predict_every=1000",
    "replay.schedule.sweep_fraction=0.1",
    "eval.every_frames=100000",
    "checkpoint.every_frames=100000",
]
MINATAR = ["experiment=minatar_small", "env=minatar_breakout", "replay=impper", "progress=false"]


def compose_config_from(overrides: list[str]):
    cfg = compose_job(overrides)
    validate(cfg)
    return cfg


def storage_bytes(storage) -> int:
    """Bytes the storage holds: its tensors, plus a frame memory's frames."""
    held = sum(t.numel() * t.element_size() for t in storage_data(storage).values(True, True))
    if isinstance(storage, FrameStorage):
        held += storage.frame_bytes() + storage.reference_bytes()
    return held


def folder_bytes(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.rglob("*") if path.is_file())


def filled_parts(overrides: list[str], frames: int):
    """The trainer's parts, their memory filled by the trainer's collector (random play)."""
    cfg = compose_config_from(
        [
            *overrides,
            f"replay.capacity={frames}",
            f"collector.init_random_frames={frames}",
            f"collector.total_frames={frames}",
        ]
    )
    parts = build(cfg)
    for batch in parts.collection.batches():
        parts.replay.extend(batch)
    return parts


def sizes(args) -> dict:
    out = {}
    for env_name, overrides in (("pong", PONG), ("minatar_breakout", MINATAR)):
        for memory in ("float", "frames"):
            parts = filled_parts([*overrides, f"replay.memory={memory}"], args.frames)
            replay, n = parts.replay, len(parts.replay)
            with tempfile.TemporaryDirectory() as tmp:
                replay.dumps(tmp)
                on_disk, storage_on_disk = folder_bytes(Path(tmp)), folder_bytes(Path(tmp) / "storage")
            out[f"{env_name}/{memory}"] = {
                "transitions": n,
                "storage_bytes_per_transition": storage_bytes(replay.storage) / n,
                "checkpoint_storage_bytes_per_transition": storage_on_disk / n,
                "checkpoint_replay_bytes_per_transition": on_disk / n,
                "episode_starts": int((replay.storage.get(torch.arange(n))["step_count"] == 0).sum()),
            }
            parts.close()
            print(env_name, memory, out[f"{env_name}/{memory}"], flush=True)
    for env_name in ("pong", "minatar_breakout"):
        ratio = (
            out[f"{env_name}/float"]["storage_bytes_per_transition"]
            / out[f"{env_name}/frames"]["storage_bytes_per_transition"]
        )
        out[f"{env_name}/float_over_frames"] = ratio
    return out


def median_us(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def sweep_seconds(parts, fraction: float) -> tuple[float, int]:
    schedule = parts.schedule
    schedule.sweep_fraction = fraction
    start = time.perf_counter()
    index = schedule.draw_subset() if fraction < 1 else None
    fresh = schedule.sweep(index)
    return time.perf_counter() - start, int(fresh.numel())


def timing(args) -> dict:
    """Both memories built by the trainer (Pong, ``experiment=paper_atari``) and filled with the
    same synthetic frames through ``rb.extend``; then ``rb.sample()`` (32), one sweep over
    ``--sweep-fraction`` of the memory (Nature CNN), and one write of 4 transitions (the
    trainer's ``frames_per_batch``), each a median."""
    if args.capacity % args.chunk:
        raise ValueError(f"--capacity={args.capacity} must be a multiple of --chunk={args.chunk}")
    template = real_item()
    out = {"capacity": args.capacity, "repeats": args.repeats, "sweep_fraction": args.sweep_fraction}
    for memory in ("float", "frames"):
        parts = build(
            compose_config_from([*PONG, f"replay.memory={memory}", f"replay.capacity={args.capacity}"])
        )
        filled, tail = 0, []  # the stream goes on past the fill: WRITES writes of 4 transitions
        for batch in synthetic_batches(template, args.capacity + WRITES * 4, args.chunk):
            if filled < args.capacity:
                parts.replay.extend(batch)
                filled += len(batch)
            else:
                tail.append(batch)
        fours = iter(torch.cat(tail).split(4))
        sample = median_us(parts.replay.sample, args.repeats * 20)
        write = median_us(lambda rb=parts.replay, fours=fours: rb.extend(next(fours)), WRITES - 1)
        sweeps = [sweep_seconds(parts, args.sweep_fraction) for _ in range(args.repeats)]
        seconds = statistics.median(s for s, _ in sweeps)
        out[memory] = {
            "sample_us": sample,
            "write_4_us": write,
            "sweep_seconds": seconds,
            "sweep_items": sweeps[0][1],
            "sweep_items_per_s": sweeps[0][1] / seconds,
        }
        parts.close()
        del parts
        print(memory, out[memory], flush=True)
    out["sample_frames_over_float"] = out["frames"]["sample_us"] / out["float"]["sample_us"]
    out["sweep_frames_over_float"] = out["frames"]["sweep_seconds"] / out["float"]["sweep_seconds"]
    return out


def storage_of_commit(rev: str) -> type:
    """``FrameStorage`` as commit ``rev`` wrote it (``git show``), for a before/after timing."""
    source = subprocess.run(
        ["git", "show", f"{rev}:torchrl_impper/replay/frames.py"],
        cwd=RESULTS.parents[1],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    module = types.ModuleType(f"frames_{rev}")
    exec(compile(source, f"{rev}:frames.py", "exec"), module.__dict__)
    return module.FrameStorage


def write(args) -> dict:
    """4-item writes (the trainer's batch) and ``rb.sample()`` (32) on memories of
    ``--capacity`` slots filled with the same synthetic frames, interleaved, medians."""
    template = real_item()
    memories = {"float": "float", "frames": "frames"} | ({"frames_before": "frames"} if args.before else {})
    buffers = {}
    for name, memory in memories.items():
        parts = build(
            compose_config_from([*PONG, f"replay.memory={memory}", f"replay.capacity={args.capacity}"])
        )
        if name == "frames_before":  # the same object under the older class: its code, its attributes
            parts.replay.storage.__class__ = storage_of_commit(args.before)
        for batch in synthetic_batches(template, args.capacity, args.chunk):
            parts.replay.extend(batch)
        buffers[name] = parts
    stream = synthetic_batches(template, args.capacity + args.writes * 4, args.chunk)
    fours = torch.cat(list(stream)[args.capacity // args.chunk :]).split(4)
    writes, samples = {name: [] for name in buffers}, {name: [] for name in buffers}
    for four in fours:
        for name, parts in buffers.items():
            start = time.perf_counter()
            parts.replay.extend(four)
            writes[name].append(time.perf_counter() - start)
    for _ in range(args.writes // 4):
        for name, parts in buffers.items():
            start = time.perf_counter()
            parts.replay.sample()
            samples[name].append(time.perf_counter() - start)
    index = torch.arange(args.capacity)
    want = buffers["float"].replay.storage.get(index)
    out = {
        "capacity": args.capacity,
        "writes": len(fours),
        "samples": args.writes // 4,
        "before": args.before,
    }
    for name, parts in buffers.items():
        got = parts.replay.storage.get(index)
        out[name] = {
            "write_4_us": statistics.median(writes[name][1:]) * 1e6,
            "sample_us": statistics.median(samples[name][1:]) * 1e6,
            "stacks_equal_float": all(torch.equal(got[k], want[k]) for k in ("pixels", ("next", "pixels"))),
        }
        print(name, out[name], flush=True)
        parts.close()
    return out


def real_item():
    """One transition of the trainer's Pong memory (its keys, shapes and dtypes)."""
    parts = filled_parts([*PONG, "replay.memory=frames"], 32)
    item = parts.replay.storage.get(0).exclude("index", "timestamp")
    parts.close()
    return item


def synthetic_batches(template, count: int, chunk: int):
    """``count`` items shaped like ``template`` (one real Pong item): one endless episode of
    random ``uint8`` frames, stacked as ``CatFrames(4)`` stacks them, ``chunk`` at a time."""
    generator = torch.Generator().manual_seed(0)
    previous = torch.randint(0, 256, (4, 84, 84), dtype=torch.uint8, generator=generator)
    for start in range(0, count, chunk):
        size = min(chunk, count - start)
        stream = torch.cat(
            [previous, torch.randint(0, 256, (size, 84, 84), dtype=torch.uint8, generator=generator)]
        )
        windows = stream.unfold(0, 4, 1).permute(0, 3, 1, 2)  # [size + 1, 4, 84, 84]
        batch = template.expand(size).clone()
        batch["pixels"] = windows[:size].div(255)
        batch["next", "pixels"] = windows[1 : size + 1].div(255)
        steps = torch.arange(3 + start, 3 + start + size)
        batch["step_count"] = steps.reshape(batch["step_count"].shape)
        previous = stream[-4:]
        yield batch


def fast_fill(replay, template, count: int, chunk: int) -> None:
    """Fills ``replay`` through ``rb.extend`` (writer, sampler and storage at work, the write's
    checks included) with one synthetic chunk of frames written again and again under new step
    counts (each repeat's first stacks reach into the previous repeat, so they are kept as side
    frames: a few frames a chunk)."""
    batch = next(synthetic_batches(template, chunk, chunk))
    for start in range(0, count, chunk):
        size = min(chunk, count - start)
        part = batch[:size].clone()
        part["step_count"] = torch.arange(3 + start, 3 + start + size).reshape(part["step_count"].shape)
        replay.extend(part)


def full(args) -> dict:
    baseline = rss_bytes()
    template = real_item()
    cfg = compose_config_from(
        [*PONG, f"replay.capacity={args.capacity}", "replay.schedule.sweep_fraction=0.01"]
    )
    parts = build(cfg)
    built = rss_bytes()
    start = time.perf_counter()
    fast_fill(parts.replay, template, args.capacity, args.chunk)
    filled = rss_bytes()
    out = {
        "capacity": args.capacity,
        "fill_seconds": time.perf_counter() - start,
        "rss_before_build": baseline,
        "rss_built": built,
        "rss_filled": filled,
        "rss_growth_per_transition": (filled["rss_bytes"] - built["rss_bytes"]) / args.capacity,
        "storage_bytes_per_transition": storage_bytes(parts.replay.storage) / args.capacity,
        "sample_us": median_us(parts.replay.sample, args.repeats * 20),
    }
    seconds, items = sweep_seconds(parts, 0.01)
    out |= {
        "sweep_fraction": 0.01,
        "sweep_seconds": seconds,
        "sweep_items": items,
        "sweep_items_per_s": items / seconds,
    }
    out["rss_end"] = rss_bytes()
    out["ru_maxrss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    parts.close()
    return out


def reset_peak_rss() -> bool:
    """Resets this process's ``VmHWM`` to its current RSS (Linux: ``5`` into ``clear_refs``)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def checkpoint_peak(args) -> dict:
    """Peak RSS added by ``rb.dumps`` of a full memory of ``--capacity`` Pong transitions."""
    template = real_item()
    parts = build(compose_config_from([*PONG, f"replay.capacity={args.capacity}"]))
    fast_fill(parts.replay, template, args.capacity, args.chunk)
    memory = storage_bytes(parts.replay.storage)
    out = {"capacity": args.capacity, "storage_bytes": memory}
    with tempfile.TemporaryDirectory() as tmp:
        for name, target in (("storage", parts.replay.storage), ("replay", parts.replay)):
            if not reset_peak_rss():
                raise RuntimeError("dumps: /proc/self/clear_refs is not writable, the peak cannot be reset")
            before = rss_bytes()
            start = time.perf_counter()
            target.dumps(Path(tmp) / name)
            seconds = time.perf_counter() - start
            after = rss_bytes()
            growth = after["peak_rss_bytes"] - before["rss_bytes"]
            out[name] = {
                "rss_before": before,
                "rss_after": after,
                "seconds": seconds,
                "on_disk_bytes": folder_bytes(Path(tmp) / name),
                "peak_growth_bytes": growth,
                "peak_growth_per_transition": growth / args.capacity,
                "peak_over_memory": (memory + growth) / memory,
            }
            print(name, out[name], flush=True)
    parts.close()
    return out


TIME_LOG = "time.log"  # a run's output under /usr/bin/time -v, in its run folder


def timed_run(overrides: list[str], run_dir: Path) -> str:
    """One ``impper-train`` run under ``/usr/bin/time -v`` into ``run_dir``; its output (the
    trainer's and ``time``'s report) is also kept in ``run_dir / TIME_LOG``."""
    command = ["/usr/bin/time", "-v", sys.executable, "-m", "torchrl_impper.train", *overrides]
    done = subprocess.run([*command, f"hydra.run.dir={run_dir}"], capture_output=True, text=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / TIME_LOG).write_text(done.stdout + done.stderr)
    if done.returncode:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-4000:]}")
    return done.stderr


def replay_checkpoint_bytes(run_dir: Path) -> int:
    """Bytes on disk of the replay storage in the run's newest checkpoint."""
    checkpoint = max((run_dir / "checkpoints").iterdir())
    return folder_bytes(next((checkpoint / "components").glob("*-replay")) / "storage")


def peak_rss_of_run(memory: str, capacity: int, frames: int, run_dir: Path) -> tuple[int, int]:
    """Maximum RSS (bytes) of one training run under ``/usr/bin/time -v``, and its checkpoint's
    replay storage size on disk."""
    output = timed_run(
        [
            *PONG,
            f"replay.memory={memory}",
            f"replay.capacity={capacity}",
            f"collector.total_frames={frames}",
            f"collector.init_random_frames={frames}",
        ],
        run_dir,
    )
    return maximum_rss(output), replay_checkpoint_bytes(run_dir)


def peak(args) -> dict:
    out = {"frames_per_run": args.frames, "capacities": [1000, args.frames]}
    with tempfile.TemporaryDirectory() as tmp:
        for memory in args.memories:
            runs = [
                peak_rss_of_run(memory, c, args.frames, Path(tmp) / f"{memory}_{c}")
                for c in out["capacities"]
            ]
            extra = args.frames - 1000
            out[memory] = {
                "peak_rss_bytes": [r for r, _ in runs],
                "checkpoint_storage_bytes": [c for _, c in runs],
                "peak_rss_growth_per_transition": (runs[1][0] - runs[0][0]) / extra,
                "checkpoint_growth_per_transition": (runs[1][1] - runs[0][1]) / extra,
            }
            print(memory, out[memory], flush=True)
    return out


def finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds the :data:`SHORTENED` run, run to its end (``train.log``'s last line
    is the trainer's ``done:``)."""
    overrides = run_dir / ".hydra" / "overrides.yaml"
    if not overrides.exists():
        return False
    given = {o for o in OmegaConf.load(overrides) if not o.startswith("hydra.run.dir=")}
    if given != set(SHORTENED):
        raise SystemExit(f"{run_dir} holds another run ({sorted(given)}); pass a new --run-dir")
    lines = (run_dir / "train.log").read_text().splitlines()
    total = OmegaConf.load(run_dir / "config_resolved.yaml").collector.total_frames
    return bool(lines) and lines[-1].startswith(f"done: {total} frames")


def as_dict(curve) -> dict:
    """A logged scalar's ``(frames, values)`` as ``{frame: value}``."""
    frames, values = curve
    return dict(zip(frames.tolist(), values.tolist(), strict=True))


def learning_rss_growth(scalars, warm_up: int) -> float:
    """RSS growth per stored transition while the run learns: from the first logging step after the
    ``warm_up`` frames (networks, optimiser and the first sweep's buffers are allocated by then) to
    the last."""
    frames, rss = scalars["memory/rss_bytes"]
    size_at = as_dict(scalars["impper/size"])
    first = next(i for i, f in enumerate(frames) if f > warm_up and f in size_at)
    return float((rss[-1] - rss[first]) / (size_at[frames[-1]] - size_at[frames[first]]))


def shortened(args) -> dict:
    run_dir = args.run_dir
    if not finished(run_dir):
        shutil.rmtree(run_dir, ignore_errors=True)
        timed_run(SHORTENED, run_dir)
    scalars = read_scalars(run_dir)
    frames, rss = scalars["memory/rss_bytes"]
    items = scalars["impper/size"][1][-1]
    swept_at, swept = scalars["sweep/swept_items"]
    seconds = scalars["time/train_seconds"][1][-1]
    return {
        "overrides": SHORTENED,
        "run_dir": str(run_dir),
        "train_log": (run_dir / "train.log").read_text().splitlines(),
        "frames": int(frames[-1]),
        "train_seconds": seconds,
        "frames_per_second": float(frames[-1]) / seconds,
        "stored_items": int(items),
        "rss_bytes": {"frames": frames.tolist(), "values": rss.tolist()},
        "peak_rss_bytes_logged": int(scalars["memory/peak_rss_bytes"][1].max()),
        "maximum_rss_bytes_final_checkpoint_included": maximum_rss((run_dir / TIME_LOG).read_text()),
        "rss_growth_per_transition": learning_rss_growth(
            scalars, OmegaConf.load(run_dir / "config_resolved.yaml").collector.init_random_frames
        ),
        # the committed copy of a run folder has no checkpoints: None there
        **(
            {
                "checkpoint": max((run_dir / "checkpoints").iterdir()).name,
                "checkpoint_storage_bytes_per_transition": replay_checkpoint_bytes(run_dir) / items,
            }
            if (run_dir / "checkpoints").exists()
            else {"checkpoint": None, "checkpoint_storage_bytes_per_transition": None}
        ),
        "sweeps": {
            "frames": swept_at.tolist(),
            "swept_items": swept.tolist(),
            **{
                name: scalars[f"sweep/{name}"][1].tolist()
                for name in ("tv_distance", "kl_real_stored", "never_replayed", "model_fitted")
            },
        },
        "eval_return": as_dict(scalars["eval/return"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("part", choices=("sizes", "timing", "write", "peak", "full", "dumps", "shortened"))
    parser.add_argument("--frames", type=int, default=3000, help="sizes, peak: frames collected per memory")
    parser.add_argument("--capacity", type=int, default=20_000, help="timing, full, dumps: memory slots")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sweep-fraction", type=float, default=0.1, help="timing: the sweeps' fraction")
    parser.add_argument("--chunk", type=int, default=1000, help="full, dumps: items per rb.extend")
    parser.add_argument("--memories", nargs="+", default=["frames", "float"], help="peak: which memories")
    parser.add_argument("--writes", type=int, default=2000, help="write: 4-item writes timed")
    parser.add_argument("--before", default=None, help="write: also time the FrameStorage of this commit")
    parser.add_argument("--run-dir", type=Path, default=Path("runs/atari_shortened"), help="shortened")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    result = {
        "part": args.part,
        "machine": environment(),
        **{
            "sizes": sizes,
            "timing": timing,
            "write": write,
            "peak": peak,
            "full": full,
            "dumps": checkpoint_peak,
            "shortened": shortened,
        }[args.part](args),
    }
    result["machine_after"] = {"load_average": environment()["load_average"]}
    out = args.out or RESULTS / f"frame_memory_{args.part}.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
