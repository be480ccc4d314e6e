"""Imp-PER against TorchRL's native PER path: one plain TorchRL loop, three ways of replaying.

The baseline a user switching from plain TorchRL compares with is TorchRL's own PER path, not PER
run through :class:`~torchrl_impper.ImpPERLoss`. This script times, side by side in one process,
the same plain loop (no trainer) on the same collector data with the same network and
hyperparameters (the Hydra config's, ``configs/``):

* ``native_per``: ``TensorDictReplayBuffer(LazyTensorStorage, PrioritizedSampler)`` (TorchRL's
  default ``RoundRobinWriter``) and the bare ``DQNLoss`` reading ``priority_weight`` itself
  (``use_prioritized_weights=True``, ``reduction="mean"``);
* ``per_wrapper``: the same buffer, the loss through ``ImpPERLoss(correction="per")`` (the ``per``
  column of ``scripts/benchmarks/loop_cost.py``);
* ``impper``: ``TensorDictReplayBuffer(LazyTensorStorage, ImpPERSampler, TimestampWriter)``,
  ``ImpPERLoss(DQNLoss)`` and ``ImpPERSchedule.step()`` every iteration.

One iteration, the same code for all three::

    schedule.step()                              # Imp-PER: counts, predicts every D steps
    batch = rb.sample().to(device)
    loss(batch)["loss"].backward(); clip_grad_norm_(params, grad_clip)
    optimizer.step(); optimizer.zero_grad(); HardUpdate.step()
    rb.update_tensordict_priority(batch)
    LinearScheduler(sampler, "beta").step()
    every updates_per_batch iterations: rb.extend(the next frames_per_batch collector frames)

**The sweep, amortised.** With K = ``replay.refit_every`` a sweep would land in one round out of
K / ``--updates`` and make that round an outlier. So the in-loop schedule refits only on its first
(untimed) step, one sweep + refit (``sampler.refit(schedule.sweep())``, what a sweep step runs) is
timed in every round as a candidate of its own, and Imp-PER's cost per iteration is the round's
time per iteration plus that round's sweep / K. Rounds rotate the candidates' order; the reports
are medians over rounds and the **median of per-round ratios** (Imp-PER / native PER, ...).

``--loss`` adds the loss alone: forward + backward of the native ``DQNLoss`` (``priority_weight``
from ``PrioritizedSampler``), of ``ImpPERLoss(DQNLoss)`` (an ``ImpPERSampler`` batch) and of the
inner loss with ``reduction="none"`` and a plain ``.mean()`` (what any wrapper pays at least), on
one fixed batch each, in interleaved blocks.

    python scripts/benchmarks/native_cost.py --cases cartpole:32 cartpole:256 --rounds 21 --updates 200 --loss
    python scripts/benchmarks/native_cost.py --cases cartpole:32 --rounds 3 --updates 20 --out /tmp/smoke.json

A task names its config overrides (``TASKS``); the agent is the trainers' own for its
``algo`` (``trainers/build.py:AGENTS``), so ``walker`` (``experiment=paper_mujoco``) times
``DDPGLoss`` the same three ways, its ``loss_actor`` and ``loss_value`` summed for backward (the
wrapper's Imp-PER weights on the critic only, as the preset has them):

    python scripts/benchmarks/native_cost.py --cases walker:32 walker:256 --rounds 11 --updates 100 --loss \
        --loss-calls 150 --out results/native_cost/native_cost_ddpg.json

``--compile`` runs every candidate's forward + backward through ``torch.compile``, as the trainers'
``compile.compile=true`` does (compiled before the timed rounds), so the wrapper's overhead is taken
against TorchRL's loss compiled the same way:

    python scripts/benchmarks/native_cost.py --cases cartpole:32 cartpole:256 --loss --compile \
        --out results/native_cost/native_cost_compiled.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shlex
import statistics
import sys
import time
from dataclasses import dataclass
from functools import partial
from itertools import cycle
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.scheduler import LinearScheduler

from torchrl_impper import ImpPERLoss, ImpPERSchedule, TimestampWriter
from torchrl_impper.analysis import environment
from torchrl_impper.envs import make_env
from torchrl_impper.train import compose_job
from torchrl_impper.trainers.build import AGENTS

ROOT = Path(__file__).resolve().parents[2]
CANDIDATES = ("native_per", "per_wrapper", "impper")
NEVER = 10**15  # a refit period no measurement reaches
TASKS = {
    "cartpole": [],
    "pong": ["env=pong"],
    "walker": ["experiment=paper_mujoco", "env=walker2d"],  # DDPG
}


@dataclass
class Loop:
    """One candidate's parts; :meth:`iteration` is the plain loop's body."""

    name: str
    rb: TensorDictReplayBuffer
    loss: Any  # the TorchRL loss (native) or ImpPERLoss
    loss_keys: tuple[str, ...]  # the outputs summed for backward
    optimizer: torch.optim.Optimizer
    target_updater: Any
    beta: LinearScheduler
    schedule: ImpPERSchedule | None
    frames: Any  # iterator over collector batches for the writes between updates
    grad_clip: float
    updates_per_batch: int
    device: torch.device
    backward: Any  # batch -> the sum of loss(batch)[loss_keys] .backward(), eager or compiled
    steps: int = 0

    def iteration(self) -> None:
        if self.schedule is not None:
            self.schedule.step()
        batch = self.rb.sample().to(self.device)
        self.backward(batch)
        torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.grad_clip)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.target_updater.step()
        self.rb.update_tensordict_priority(batch)
        self.beta.step()
        self.steps += 1
        if self.steps % self.updates_per_batch == 0:
            self.rb.extend(next(self.frames))

    def sweep(self) -> None:
        """One sweep + refit of the whole memory, as a sweep step of the schedule runs it."""
        self.rb.sampler.refit(self.schedule.sweep())


def config(task: str, batch_size: int, device: str, extra: list[str]) -> Any:
    # the trainers' own step eager, as for the committed results (--compile compiles the candidates)
    overrides = [*TASKS[task], f"replay.batch_size={batch_size}", f"device={device}", "compile.compile=false"]
    return compose_job([*overrides, *extra])


def collect(cfg: Any, frames: int) -> list[TensorDictBase]:
    """``frames`` random-policy frames of the task, as flat collector batches of
    ``frames_per_batch`` (the loop writes one batch every ``updates_per_batch`` iterations)."""
    env = make_env(cfg.env, seed=cfg.seed)
    fpb = cfg.collector.frames_per_batch
    collector = Collector(env, None, frames_per_batch=fpb, total_frames=-(-frames // fpb) * fpb)
    batches = [data.reshape(-1).clone() for data in collector]
    collector.shutdown()
    return batches


def build(
    name: str, cfg: Any, fill: list[TensorDictBase], pool: list[TensorDictBase], compiled: bool = False
) -> Loop:
    rc, device = cfg.replay, torch.device(cfg.device)
    torch.manual_seed(cfg.seed)  # the same initial network for every candidate
    env = make_env(cfg.env, seed=cfg.seed)
    wrap = {
        "native_per": lambda inner, **_: inner,  # the wrapper's options (weight_actor) are its own
        "per_wrapper": partial(ImpPERLoss, correction="per"),
        "impper": partial(ImpPERLoss, correction="impper"),
    }[name]
    agent = AGENTS[cfg.algo.name](cfg, env, wrap)
    env.close()
    loss = agent.loss.to(device)
    if name == "native_per":  # TorchRL's own PER path: the loss reads priority_weight itself
        loss.use_prioritized_weights, loss.reduction = True, "mean"
    else:
        loss.report_diagnostics = False  # as the trainer runs every step but the logged one
    generator = torch.Generator().manual_seed(cfg.seed)
    if name == "impper":  # the sampler and schedule nodes of configs/replay/impper.yaml
        sampler, writer = instantiate(rc.sampler)(), TimestampWriter()
    else:  # TorchRL's PrioritizedSampler with the same alpha, beta and eps; its default writer
        sampler, writer = PrioritizedSampler(rc.capacity, rc.alpha, rc.beta, rc.eps), None
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(rc.capacity),
        sampler=sampler,
        **({} if writer is None else {"writer": writer}),
        batch_size=rc.batch_size,
        generator=generator,
    )
    for data in fill:
        rb.extend(data.clone())
    schedule = None
    if name == "impper":
        schedule = instantiate(rc.schedule)(rb, loss.td_error)
        if not isinstance(schedule, ImpPERSchedule):
            raise TypeError(f"replay.schedule built {type(schedule).__name__}, not ImpPERSchedule")
        schedule.refit_every = NEVER  # the first step sweeps; later sweeps are timed apart (module doc)
    beta = LinearScheduler(sampler, "beta", final_value=rc.beta_end, num_steps=10**6)

    def backward(batch: TensorDictBase) -> None:
        out = loss(batch)
        sum(out[key] for key in agent.loss_keys).backward()

    loop = Loop(
        name,
        rb,
        loss,
        agent.loss_keys,
        agent.optimizer,
        agent.target_updater,
        beta,
        schedule,
        cycle([data.clone() for data in pool]),
        agent.grad_clip,
        cfg.collector.updates_per_batch,
        device,
        torch.compile(backward) if compiled else backward,
    )
    loop.iteration()  # untimed: Imp-PER's first schedule step is its first sweep (and compiles)
    return loop


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, calls: int, device: torch.device) -> float:
    """Seconds per call over ``calls`` back-to-back calls, garbage collector off."""
    gc_enabled = gc.isenabled()
    gc.disable()
    try:
        synchronize(device)
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        synchronize(device)
        return (time.perf_counter() - start) / calls
    finally:
        if gc_enabled:
            gc.enable()


def median_ratio(numerator: list[float], denominator: list[float]) -> float:
    return statistics.median(a / b for a, b in zip(numerator, denominator, strict=True))


def measure_loop(loops: dict[str, Loop], rounds: int, updates: int, refit_every: int) -> dict[str, Any]:
    names = [*loops, "impper_sweep"] if "impper" in loops else list(loops)
    calls = {name: updates for name in loops} | {"impper_sweep": 1}
    fns = {name: loop.iteration for name, loop in loops.items()}
    if "impper" in loops:
        fns["impper_sweep"] = loops["impper"].sweep
    device = next(iter(loops.values())).device
    seconds: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            seconds[name].append(timed(fns[name], calls[name], device))
    rows = {name: seconds[name] for name in loops}
    if "impper" in loops:  # the sweep every K iterations, amortised round by round
        rows["impper_amortised"] = [
            step + sweep / refit_every
            for step, sweep in zip(seconds["impper"], seconds["impper_sweep"], strict=True)
        ]
    summary: dict[str, Any] = {
        "median_seconds_per_iteration": {name: statistics.median(v) for name, v in rows.items()},
        "rounds_seconds_per_iteration": rows,
        "refit_every": refit_every,
    }
    if "impper" in loops:
        summary["sweep_seconds"] = statistics.median(seconds["impper_sweep"])
        summary["sweep_rounds_seconds"] = seconds["impper_sweep"]
        summary["sweep_amortised_fraction_of_iteration"] = median_ratio(
            [s / refit_every for s in seconds["impper_sweep"]], rows["impper_amortised"]
        )
    ratios = {}
    for numerator, denominator in (
        ("impper_amortised", "native_per"),
        ("impper", "native_per"),
        ("per_wrapper", "native_per"),
        ("impper_amortised", "per_wrapper"),
    ):
        if numerator in rows and denominator in rows:
            ratios[f"{numerator}/{denominator}"] = median_ratio(rows[numerator], rows[denominator])
    summary["median_of_round_ratios"] = ratios
    return summary


def measure_loss(loops: dict[str, Loop], rounds: int, calls: int, compiled: bool = False) -> dict[str, Any]:
    """Forward + backward of each candidate's loss on one fixed batch of its own buffer."""
    fns = {}
    for name, loop in loops.items():
        batch = loop.rb.sample().to(loop.device)

        def step(backward=loop.backward, batch=batch, optimizer=loop.optimizer) -> None:
            backward(batch)
            optimizer.zero_grad(set_to_none=True)

        fns[name] = step
    if "impper" in loops:  # the floor of any wrapper: per-sample loss, then a plain mean
        inner, batch = (
            loops["impper"].loss.loss_module,
            loops["impper"].rb.sample().to(loops["impper"].device),
        )
        optimizer = loops["impper"].optimizer

        keys = loops["impper"].loss_keys

        def inner_backward(batch: TensorDictBase) -> None:
            out = inner(batch)
            sum(out[key].mean() for key in keys).backward()

        inner_backward = torch.compile(inner_backward) if compiled else inner_backward

        def unweighted() -> None:
            inner_backward(batch)
            optimizer.zero_grad(set_to_none=True)

        fns["inner_none_mean"] = unweighted
    device = next(iter(loops.values())).device
    names = list(fns)
    for fn in fns.values():
        timed(fn, max(1, calls // 10), device)
    seconds: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            seconds[name].append(timed(fns[name], calls, device))
    return {
        "median_seconds": {name: statistics.median(v) for name, v in seconds.items()},
        "rounds_seconds": seconds,
        "median_of_round_ratios_to_native_per": {
            name: median_ratio(v, seconds["native_per"])
            for name, v in seconds.items()
            if name != "native_per"
        },
    }


def markdown(results: dict[str, Any]) -> str:
    lines = [
        "| case | native PER (ms) | PER via wrapper (ms) | Imp-PER (ms) | Imp-PER + sweep/K (ms) "
        "| sweep (ms) | Imp-PER / native PER | PER via wrapper / native PER |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for case, summary in results["cases"].items():
        loop = summary["loop"]
        ms = {k: 1e3 * v for k, v in loop["median_seconds_per_iteration"].items()}
        ms = {name: ms.get(name, float("nan")) for name in (*CANDIDATES, "impper_amortised")}
        ratios = loop["median_of_round_ratios"]
        lines.append(
            f"| {case} | {ms['native_per']:.3f} | {ms['per_wrapper']:.3f} "
            f"| {ms['impper']:.3f} | {ms['impper_amortised']:.3f} "
            f"| {1e3 * loop.get('sweep_seconds', float('nan')):.1f} "
            f"| {ratios.get('impper_amortised/native_per', float('nan')):.3f} "
            f"| {ratios.get('per_wrapper/native_per', float('nan')):.3f} |"
        )
    loss_rows = [(case, s["loss"]) for case, s in results["cases"].items() if "loss" in s]
    if loss_rows:
        lines += [
            "",
            "| case | loss fwd+bwd | median (µs) | / native PER |",
            "|---|---|---:|---:|",
        ]
        for case, loss in loss_rows:
            for name, value in loss["median_seconds"].items():
                ratio = loss["median_of_round_ratios_to_native_per"].get(name, 1.0)
                lines.append(f"| {case} | {name} | {1e6 * value:.1f} | {ratio:.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["cartpole:32", "cartpole:256"], help="<task>:<batch>")
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=CANDIDATES)
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--updates", type=int, default=200, help="iterations per timed block")
    parser.add_argument(
        "--fill", type=int, default=None, help="frames in each memory (default: replay.capacity)"
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--loss", action="store_true", help="also time the loss forward + backward alone")
    parser.add_argument("--loss-calls", type=int, default=300)
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides")
    parser.add_argument("--compile", action="store_true", help="torch.compile each forward + backward")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "native_cost" / "native_cost.json")
    args = parser.parse_args()
    if "native_per" not in args.candidates:
        parser.error("--candidates must include native_per: every ratio is taken against it")
    torch.set_num_threads(args.threads)
    if args.compile:  # the candidates share build()'s backward code object, so dynamo keeps all their
        # graphs (DDPG: about 4 each, DQN: 1) under one recompile limit (8); past it a candidate
        # would run eager. Raised so that each compiles as it would alone.
        torch._dynamo.config.recompile_limit = max(
            torch._dynamo.config.recompile_limit, 8 * len(args.candidates) + 8
        )
    results: dict[str, Any] = {
        "command": shlex.join(["python", *sys.argv]),
        "environment": environment(),
        "torch_threads": torch.get_num_threads(),
        "compiled": args.compile,
        "dynamo_recompile_limit": torch._dynamo.config.recompile_limit,
        "cases": {},
    }
    for case in args.cases:
        task, batch = case.split(":")
        cfg = config(task, int(batch), args.device, args.extra)
        fill = args.fill or cfg.replay.capacity
        pool_frames = (
            args.rounds * args.updates // cfg.collector.updates_per_batch + 2
        ) * cfg.collector.frames_per_batch
        frames = collect(cfg, fill + pool_frames)
        cut = -(-fill // cfg.collector.frames_per_batch)
        loops = {name: build(name, cfg, frames[:cut], frames[cut:], args.compile) for name in args.candidates}
        summary = {"loop": measure_loop(loops, args.rounds, args.updates, cfg.replay.refit_every)}
        if args.loss:
            summary["loss"] = measure_loss(loops, args.rounds, args.loss_calls, args.compile)
        results["cases"][case] = summary
        print(markdown({"cases": {case: summary}}), flush=True)
    results["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(markdown(results))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
