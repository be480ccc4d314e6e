"""The fixed cost of one ``torch.compile``'d call on this machine, beside the tensor tree's kernels.

A compiled call pays dynamo's frame evaluation and guards, AOTAutograd's runtime wrappers and
Inductor's Python wrapper (one buffer allocation per intermediate) before and after its kernel.
For a kernel of a few microseconds of arithmetic that fixed cost is the call. Timed here, each in
interleaved rounds of back-to-back calls (``bench_sampler.py``'s ``interleave``), one torch thread:

* ``eager_op``: ``x * 2.0`` on 32 float64 numbers, eager (one ATen dispatch);
* ``compiled_op``: the same function through ``torch.compile`` (the fixed cost plus a trivial kernel);
* ``draw`` and ``write``: the tensor tree's compiled kernels (``tensor_sampler.draw`` and
  ``tensor_sampler.write_priorities``) at N items and batch B, uniforms and slots drawn beforehand;
* ``draw_eager`` and ``write_eager``: the same kernels eager.

Usage::

    python scripts/benchmarks/compile_call_cost.py --out results/bench_speed/compile_call_cost.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from itertools import cycle
from pathlib import Path

import torch

from torchrl_impper.analysis import environment
from torchrl_impper.replay import tensor_sampler
from torchrl_impper.replay.sum_tree import TensorSumTree, compiled

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampler import interleave  # noqa: E402  (the interleaved timing)

F64 = torch.float64


def double(x: torch.Tensor) -> torch.Tensor:
    return x * 2.0


def candidates(size: int, batch: int, seed: int) -> dict:
    """The calls timed, each a closure over pre-drawn inputs (cycled, so no input repeats back to
    back and no call allocates its inputs)."""
    generator = torch.Generator().manual_seed(seed)
    tree = TensorSumTree(size)
    tree.write(torch.arange(size), torch.rand(size, dtype=F64, generator=generator))
    uniforms = cycle([torch.rand(batch, dtype=F64, generator=generator) for _ in range(64)])
    slots = cycle([torch.randint(0, size, (batch,), generator=generator) for _ in range(64)])
    priority = torch.rand(batch, dtype=F64, generator=generator)
    beta = torch.tensor(0.4, dtype=F64)
    x = torch.rand(batch, dtype=F64, generator=generator)
    compiled_double = torch.compile(double, fullgraph=True)
    kernels = {
        "draw": compiled(tensor_sampler.draw),
        "write": compiled(tensor_sampler.write_priorities),
        "draw_eager": tensor_sampler.draw,
        "write_eager": tensor_sampler.write_priorities,
    }

    def drawing(name: str):
        return lambda: kernels[name](tree.sums, tree.mins, next(uniforms), beta, tree.depth)

    def writing(name: str):
        return lambda: kernels[name](tree.sums, tree.mins, next(slots), priority, 1e-8, 0.6, tree.depth)

    return {
        "eager_op": lambda: double(x),
        "compiled_op": lambda: compiled_double(x),
        "draw": drawing("draw"),
        "write": writing("write"),
        "draw_eager": drawing("draw_eager"),
        "write_eager": writing("write_eager"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=100_000)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--rounds", type=int, default=11)
    parser.add_argument("--calls", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = environment()
    timings = interleave({"calls": candidates(args.size, args.batch, args.seed)}, args.rounds, args.calls)
    rows = {name: {"median_us": statistics.median(v), "rounds_us": v} for name, v in timings["calls"].items()}
    results = {
        "command": " ".join(sys.argv),
        "size": args.size,
        "batch": args.batch,
        "calls_per_block": args.calls,
        "environment": start,
        "load_average_at_end": list(environment()["load_average"]),
        "per_call": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    for name, row in rows.items():
        print(f"{name:12s} {row['median_us']:8.1f} us")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
