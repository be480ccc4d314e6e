"""What a run tells its user while it goes (:class:`~.run.Run`'s loop): the budget as it starts,
a progress bar of frames with the last training and greedy returns, the compile time once per
compile, and one estimate of the wall time left."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import tqdm

from torchrl_impper._console import labelled

if TYPE_CHECKING:
    from torchrl_impper.trainers.fused_step import CompileClocks

ESTIMATE_AFTER = (50, 30.0)  # learning batches, seconds: the wall-time estimate comes after either


def duration(seconds: float) -> str:
    """``42 s``, ``6.5 min``, ``3.2 h``, ``1.4 days``."""
    for unit, size in (("days", 86_400), ("h", 3_600), ("min", 60)):
        if seconds >= 2 * size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} s"


def budget_line(cfg: Any, frames: int) -> str:
    """The frame budget and where the run may stop early, said as the loop starts at ``frames``."""
    start = f", from {frames:,} (resumed)" if frames else ""
    threshold, stop = cfg.eval.stop_return, ""
    if threshold is not None:
        stop = f"; stops early at a greedy return >= {threshold} (eval.stop_return)"
    return f"budget: {cfg.collector.total_frames:,} frames (collector.total_frames){start}{stop}"


class Progress:
    """One loop's progress bar and lines (said through ``say``), from ``frames`` to
    ``total_frames``; ``compile_clock`` is the run's (:class:`~.fused_step.CompileClocks`: its
    ``seconds`` so far and the ``parts`` it times)."""

    def __init__(
        self,
        total_frames: int,
        frames: int,
        updates_per_batch: int,
        compile_clock: CompileClocks,
        say: Callable[[str], None],
        *,
        enabled: bool,
    ) -> None:
        self.total_frames, self.updates_per_batch = total_frames, updates_per_batch
        self.compile_clock, self.say = compile_clock, say
        self.bar = tqdm.tqdm(
            total=total_frames,
            initial=frames,
            disable=not enabled,
            desc=labelled("").strip() or None,  # a sweep job's [job N]
            unit="frames",
            dynamic_ncols=True,
            mininterval=1.0 if sys.stderr.isatty() else 60.0,  # a redirected stderr: a line a minute
        )
        self._shown: tuple[float, float] | None = None
        self._compile_said = compile_clock.seconds
        self._rate_from: tuple[int, int, float, float] | None = None  # updates, frames, clock, compiling
        self._estimated = False

    def after_batch(self, updates: int, frames: int, returns: tuple[float, float]) -> None:
        """What a batch may have to say: a compile it ran, the estimate once it is due, and the
        bar at ``frames`` with the last (training, greedy) ``returns``."""
        self._report_compile()
        self._estimate(updates, frames)
        self.show(frames, returns)

    def show(self, frames: int, returns: tuple[float, float]) -> None:
        """Moves the bar to ``frames`` and, when they changed (formatting costs), shows
        ``returns``."""
        self.bar.update(frames - self.bar.n)
        if returns != self._shown:
            self.bar.set_postfix(train_return=returns[0], eval_return=returns[1], refresh=False)
            self._shown = returns

    def close(self) -> None:
        self.bar.close()

    def _report_compile(self) -> None:
        """Says how long the compiled parts took to trace and compile, once per compile."""
        seconds = self.compile_clock.seconds
        if seconds > self._compile_said:
            took = seconds - self._compile_said
            self.say(
                f"compiled {self.compile_clock.parts} in {took:.1f} s (torch.compile: once per graph; "
                "compile.compile=false runs eager)"
            )
            self._compile_said = seconds

    def _estimate(self, updates: int, frames: int) -> None:
        """Once, after :data:`ESTIMATE_AFTER` learning batches or seconds: the wall time the rest
        of the budget takes at the rate measured since learning began, the compile left out."""
        if self._estimated or updates == 0:
            return
        now, compiling = time.perf_counter(), self.compile_clock.seconds
        if self._rate_from is None:
            self._rate_from = (updates, frames, now, compiling)
            return
        updates_then, frames_then, since, compiled = self._rate_from
        batches = (updates - updates_then) // self.updates_per_batch
        if batches < ESTIMATE_AFTER[0] and now - since < ESTIMATE_AFTER[1]:
            return
        rate = (frames - frames_then) / max(now - since - (compiling - compiled), 1e-9)
        left = self.total_frames - frames
        self.say(
            f"estimate: {rate:,.0f} frames/s over {batches} learning batches, so about "
            f"{duration(left / rate)} for the remaining {left:,} frames (a rough estimate: evaluations "
            "ahead and a changing machine load are not in it, and the seconds spent compiling are "
            "left out of the rate)"
        )
        self._estimated = True
