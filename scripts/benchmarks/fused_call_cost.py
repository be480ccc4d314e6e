"""Where one call of the default run's ``FusedReplayStep`` spends its time.

Builds the default ``impper-train`` run's parts (DQN CartPole-v1, Imp-PER on the tensor tree,
compiled), fills the memory with the run's own warm-up frames, warms the step, then times in
interleaved rounds (medians of ``--calls`` calls each):

* ``whole``: ``step()``, what the trainer calls: the uniforms, ``graph_inputs``, the compiled
  graph, the priority check and ``record_write`` (the sampler's NumPy stamps and measured values);
* ``graph``: the compiled function alone on the same inputs (dynamo's guards, AOTAutograd's and
  Inductor's wrappers, the kernels);
* ``graph_unguarded``: the same graph compiled with every guard dropped
  (``guard_filter_fn`` returning ``False`` for each): unsafe, a measurement of what the guards
  cost only; nothing in the package runs it;
* ``whole_tensor_guards``: ``step()`` of the same run built at ``compile.guards=tensors`` (dynamo's
  tensor and global-state guards, and the step's own check of what it read from Python);
* ``traced_check``: that check alone (``traced.check``, :mod:`torchrl_impper.trainers.traced_values`).

The differences, each the median of its per-round differences (so that the machine's speed moving
between rounds cancels), are the Python around the graph (``whole - graph``) and the guards
(``graph - graph_unguarded``). Writes ``--out`` (JSON) with the machine and versions.

    python scripts/benchmarks/fused_call_cost.py --out results/bench_speed/fused_call_cost.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import types
from pathlib import Path

import torch

from torchrl_impper.analysis import environment
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.fused_step import own_code
from torchrl_impper.trainers.traced_values import keep_tensor_and_state_guards


def per_call_us(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def warm_step(overrides: list[str]) -> FusedReplayStep:
    """The run's step, its memory filled with the run's own warm-up frames, after 50 calls."""
    parts = build(compose_job(overrides))
    step = parts.update
    if not isinstance(step, FusedReplayStep):
        sys.exit(f"the default run's step is {type(step).__name__}, not FusedReplayStep")
    for data in parts.collection.batches():
        parts.replay.extend(data)
        if len(parts.replay) >= 3000:
            break
    for _ in range(50):
        step()
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=400)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    step, filtered = (warm_step(["replay=impper", f"compile.guards={g}"]) for g in ("all", "tensors"))
    arguments = step.graph_arguments(step.sampler.uniforms(step.batch_size))
    counted: dict[str, int] = {}

    def drop_all(entries):  # and count them: every guard dynamo made, and how many tensors keeps
        counted.update(made=len(entries), kept_by_tensors=sum(keep_tensor_and_state_guards(entries)))
        return [False] * len(entries)

    graph_fn = types.MethodType(own_code(FusedReplayStep.graph), step)
    unguarded_fn = torch.compile(graph_fn, fullgraph=True, options={"guard_filter_fn": drop_all})

    def graph(fn=step.compiled_graph):
        with step.step.tracing():
            fn(*arguments)

    def graph_unguarded():
        graph(unguarded_fn)

    timed = {
        "whole": step,
        "graph": graph,
        "graph_unguarded": graph_unguarded,
        "whole_tensor_guards": filtered,
        "traced_check": filtered.traced.check,
    }
    for fn in timed.values():  # the unguarded graph compiles here
        fn()
    rounds: dict[str, list[float]] = {name: [] for name in timed}
    for _ in range(args.rounds):
        for name, fn in timed.items():
            rounds[name].append(per_call_us(fn, args.calls))
    medians = {name: statistics.median(values) for name, values in rounds.items()}

    def gap(a: str, b: str) -> float:  # per round, so that the machine's speed moving between rounds cancels
        return statistics.median(x - y for x, y in zip(rounds[a], rounds[b], strict=True))

    result = {
        "command": " ".join(["python", *sys.argv]),
        "environment": environment(),
        "torch_threads": torch.get_num_threads(),
        "rounds_us": rounds,
        "median_us": medians,
        "python_around_the_graph_us": gap("whole", "graph"),
        "guards_us": gap("graph", "graph_unguarded"),
        "tensor_guards_saved_us": gap("whole", "whole_tensor_guards"),
        "guards": counted,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    for name, value in medians.items():
        print(f"{name}: {value:.0f} us")
    around, guards = result["python_around_the_graph_us"], result["guards_us"]
    print(f"python around the graph {around:.0f} us, guards {guards:.0f} us")
    print(f"compile.guards=tensors saves {result['tensor_guards_saved_us']:.0f} us a call; guards {counted}")


if __name__ == "__main__":
    main()
