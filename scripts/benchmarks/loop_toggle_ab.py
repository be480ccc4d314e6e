"""The whole training loop with the twenty-sixth sitting's three loop pieces on, against the same
code with them off, side by side in one process (issue #45).

Two ``Run``s of the Walker2d preset (``experiment=paper_mujoco env=walker2d replay=impper``,
compiled, the same seed), trained in alternating rounds of ``--frames`` frames after the warm-up
and the compile. The second has the pieces off:

* the soft target update outside the fused step's graph (``step.target = None`` before its first
  call, so the graph is traced without it and the learner steps ``ForeachSoftUpdate``);
* each batch stored by ``rb.extend`` instead of ``extend_in_place``;
* ``GatherStorage``'s write through torch's indexing instead of NumPy views;
* the OU module's own per-frame ``step`` instead of ``annealing_step``.

What it cannot turn off: the storage's one-pass layout check (before it, the write also copied
the batch to drop the excluded entries). Reports the medians of each run's env steps per second
and of the per-round ratios (on / off). A benchmark, not a test::

    python scripts/benchmarks/loop_toggle_ab.py --out results/bench_speed/loop_toggle_ab.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torchrl_impper.trainers.run as run_module
from torchrl_impper.analysis import environment
from torchrl_impper.replay.writer import extend_in_place
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.run import Run

OVERRIDES = [
    "experiment=paper_mujoco",
    "env=walker2d",
    "replay=impper",
    "progress=false",
    "eval.every_frames=1000000000",
    "eval.stop_return=null",
    "checkpoint.every_frames=0",
    "collector.total_frames=100000000",
    "collector.init_random_frames=2000",
]


def extend_by_rb(replay, data):
    return replay.extend(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    cfg = compose_job(OVERRIDES)
    with tempfile.TemporaryDirectory() as tmp:
        on, off = Run(cfg, Path(tmp) / "on"), Run(cfg, Path(tmp) / "off")
        off.learner.update.step.target = None
        off.agent.exploration_step = off.agent.act.noise.step
        writes = {id(on): extend_in_place, id(off): extend_by_rb}
        batches = {id(run): iter(run.parts.collection.batches()) for run in (on, off)}

        def train(run: Run, frames: int) -> float:
            """Env steps per second over ``frames`` iterations of ``run`` (one frame each)."""
            run_module.extend_in_place = writes[id(run)]  # the loop's write, for this run
            feed, start = batches[id(run)], time.perf_counter()
            for _ in range(frames):
                run.iteration(next(feed))
            return frames / (time.perf_counter() - start)

        for run in (on, off):
            run.start_cadence()
            train(run, 2600)  # the warm-up frames, the compile and a few hundred steps
        off.replay.storage.__dict__["_gather_views"] = None  # torch's indexing from here on
        rates: dict[str, list[float]] = {"on": [], "off": []}
        for k in range(args.rounds):
            order = (("on", on), ("off", off)) if k % 2 == 0 else (("off", off), ("on", on))
            for name, run in order:
                rates[name].append(train(run, args.frames))
        run_module.extend_in_place = extend_in_place
        on.close()
        off.close()
    ratios = [a / b for a, b in zip(rates["on"], rates["off"], strict=True)]
    result = {
        "command": "python scripts/benchmarks/loop_toggle_ab.py "
        f"--rounds {args.rounds} --frames {args.frames} --out {args.out}",
        "environment": environment(),
        "overrides": OVERRIDES,
        "steps_per_s": {name: statistics.median(values) for name, values in rates.items()},
        "on_over_off": {"median": statistics.median(ratios), "min": min(ratios), "max": max(ratios)},
        "rounds": rates,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    r = result["on_over_off"]
    print(
        f"steps/s on {result['steps_per_s']['on']:.0f}, off {result['steps_per_s']['off']:.0f}; "
        f"on/off {r['median']:.3f} ({r['min']:.3f}-{r['max']:.3f}); wrote {args.out}"
    )


if __name__ == "__main__":
    main()
