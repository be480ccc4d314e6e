"""Three pieces of the trainers' per-frame loop, each against what it replaced, in one process.

Interleaved rounds (``--rounds``), medians of the per-round ratios (new / old) and of each side's
µs per call, on the shapes of the Walker2d preset (``experiment=paper_mujoco env=walker2d``,
DDPG, 256x256 networks, batch 32):

* ``target``: a compiled ``FusedStep`` that runs the soft target update in its graph
  (``target=``), against the same step without it followed by ``ForeachSoftUpdate.step()``;
* ``extend``: one frame into the preset's Imp-PER buffer by ``extend_in_place`` against
  ``rb.extend`` (two buffers of the same build, the same frames);
* ``annealing``: DDPG's OU module and DQN's epsilon-greedy module, ``annealing_step`` past the
  schedule's end against the module's own ``step``;
* ``act``: DDPG's ``OrnsteinUhlenbeckAct`` compiled (the trainers' default) against eager, one
  Walker2d observation a call, the OU state carried.

A benchmark, not a test; writes ``--out`` (JSON) with the machine and versions::

    python scripts/benchmarks/loop_parts_cost.py --out results/bench_speed/loop_parts_cost.json
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot
from torchrl.modules import EGreedyModule, OrnsteinUhlenbeckProcessModule

from torchrl_impper import FusedStep, ImpPERLoss
from torchrl_impper.analysis import environment
from torchrl_impper.envs import make_env
from torchrl_impper.replay.writer import extend_in_place
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.agent import annealing_step
from torchrl_impper.trainers.build import AGENTS, build

PRESET = ["experiment=paper_mujoco", "env=walker2d", "replay=impper", "algo=ddpg"]


def per_call_us(fn: Callable[[], object], calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def compare(new: Callable[[], object], old: Callable[[], object], rounds: int, calls: int) -> dict:
    """Rounds of ``calls`` calls of each, alternating which goes first."""
    times: dict[str, list[float]] = {"new_us": [], "old_us": []}
    for r in range(rounds):
        order = (("new_us", new), ("old_us", old)) if r % 2 == 0 else (("old_us", old), ("new_us", new))
        for name, fn in order:
            times[name].append(per_call_us(fn, calls))
    ratios = [a / b for a, b in zip(times["new_us"], times["old_us"], strict=True)]
    summary = {name: statistics.median(values) for name, values in times.items()}
    return {**summary, "ratio_median": statistics.median(ratios), "ratio_range": [min(ratios), max(ratios)],
            "rounds": times}  # fmt: skip


def target_case(rounds: int) -> dict:
    cfg = compose_job(PRESET)

    def agent():
        torch.manual_seed(0)
        env = make_env(cfg.env, seed=0)
        made = AGENTS["ddpg"](cfg, env, functools.partial(ImpPERLoss, correction="none"))
        torch.manual_seed(1)
        return made, env.rollout(32 * 16, break_when_any_done=False)

    (ours, frames), (theirs, _) = agent(), agent()
    fused = FusedStep(ours.loss, ours.optimizer, ours.loss_keys, ours.grad_clip, target=ours.target_updater)
    plain = FusedStep(theirs.loss, theirs.optimizer, theirs.loss_keys, theirs.grad_clip)
    batches = [frames[i * 32 : (i + 1) * 32].clone() for i in range(16)]
    feed = iter(range(10**9))

    def new() -> None:
        fused(batches[next(feed) % 16])

    def old() -> None:
        plain(batches[next(feed) % 16])
        theirs.target_updater.step()

    for _ in range(5):  # compiles both
        new(), old()
    return compare(new, old, rounds, calls=16)


def extend_case(rounds: int) -> dict:
    overrides = [*PRESET, "collector.init_random_frames=100000000", "collector.total_frames=100000000"]
    ours, theirs = build(compose_job(overrides)), build(compose_job(overrides))
    frames = [data.clone() for data, _ in zip(ours.collection.batches(), range(4000), strict=False)]
    for data in frames[:1000]:  # both memories initialised and filled alike
        ours.replay.extend(data.clone())
        theirs.replay.extend(data.clone())
    feed = iter(frames[1000:] * 100)
    copies = iter(frames[1000:] * 100)

    def new() -> None:
        extend_in_place(ours.replay, next(feed).clone())

    def old() -> None:
        theirs.replay.extend(next(copies).clone())

    result = compare(new, old, rounds, calls=100)
    for parts in (ours, theirs):
        parts.close()
    return result


def annealing_case(rounds: int) -> dict:
    results = {}
    for name, make, frames in (
        (
            "ddpg_ou_unannealed_1_frame",
            lambda: OrnsteinUhlenbeckProcessModule(
                Bounded(-1.0, 1.0, (6,)), eps_end=1.0, annealing_num_steps=1
            ),
            1,
        ),
        ("dqn_egreedy_past_its_end_10_frames", lambda: EGreedyModule(OneHot(2), 1.0, 0.05, 10), 10),
    ):
        ours, theirs = make(), make()
        ours.step(20), theirs.step(20)
        skipped = annealing_step(ours)
        results[name] = compare(lambda: skipped(frames), lambda: theirs.step(frames), rounds, calls=200)  # noqa: B023
        assert torch.equal(ours.eps, theirs.eps)
    return results


def act_case(rounds: int) -> dict:
    overrides = [*PRESET, "collector.init_random_frames=100000000"]
    compiled, eager = build(compose_job(overrides)), build(compose_job([*overrides, "compile.compile=false"]))
    observation = compiled.env.reset()["observation"]
    states = {id(compiled): TensorDict(), id(eager): TensorDict()}

    def call(parts) -> Callable[[], object]:
        act, state = parts.agent.act, states[id(parts)]
        return lambda: act(observation, state, False)

    with torch.no_grad():
        for parts in (compiled, eager):
            parts.agent.act(observation, states[id(parts)], True)  # compiles the one
        result = compare(call(compiled), call(eager), rounds, calls=200)
    for parts in (compiled, eager):
        parts.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cases = {"target": target_case, "extend": extend_case, "annealing": annealing_case, "act": act_case}
    results = {name: case(args.rounds) for name, case in cases.items()}
    out = {"command": f"python scripts/benchmarks/loop_parts_cost.py --rounds {args.rounds} --out {args.out}",
           "environment": environment(), "torch_threads": 1, "results": results}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")

    def line(name: str, r: dict) -> None:
        low, high = r["ratio_range"]
        print(
            f"{name}: new {r['new_us']:.1f} us, old {r['old_us']:.1f} us, "
            f"new/old {r['ratio_median']:.3f} ({low:.3f}-{high:.3f})"
        )

    line("target", results["target"])
    line("extend", results["extend"])
    for name, r in results["annealing"].items():
        line(f"annealing {name}", r)
    line("act", results["act"])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
