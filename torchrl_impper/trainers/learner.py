"""The learner: one gradient step of an off-policy run, in the data path's order, over the parts
:func:`~.build.build` made (:class:`~.parts.Parts`)::

    schedule.step()                            # Imp-PER: sweep/refit every K, predict every D
    batch = replay.sample()                    # PER sampling; p_j, Z~, min_q ride along
    loss(batch) -> backward -> clip -> optimizer.step
    target update                              # in the fused step's graph where it is soft
    replay.update_tensordict_priority(batch)   # |td| written back, slots re-stamped
    beta annealing (TorchRL's LinearScheduler on the sampler's beta, when it has one)

On the tensor sum tree the draw, the loss, the optimiser and the priority write are one compiled
graph (:class:`~.fused_replay.FusedReplayStep`); elsewhere they are three calls. The run
(:class:`~.run.Run`) decides when a step happens and counts it.
"""

from __future__ import annotations

from typing import Any, cast

from torchrl import timeit

from torchrl_impper.trainers.fused_replay import FusedReplayStep
from torchrl_impper.trainers.fused_step import FusedStep
from torchrl_impper.trainers.parts import Parts
from torchrl_impper.trainers.update import GradientStep


class Learner:
    """Does one gradient step over ``parts`` (:meth:`step`); :attr:`last_output` is its output."""

    def __init__(self, parts: Parts) -> None:
        self.device, self.agent, self.update = parts.device, parts.agent, parts.update
        self.replay, self.schedule, self.beta_scheduler = parts.replay, parts.schedule, parts.beta_scheduler
        self.last_output: Any = None

    def step(self) -> dict[str, float]:
        """One gradient step; returns the sweep's diagnostics (``sweep/<key>``) on a step that
        sweeps, else nothing."""
        logs: dict[str, float] = {}
        if isinstance(self.update, FusedReplayStep | FusedStep):
            self.update.traced.check()  # compile.guards=tensors: a refusal before anything changes
        with timeit("sum_model"):
            sweep = self.schedule.step()
        if isinstance(self.update, FusedReplayStep):
            with timeit("learner"):  # the draw and the priority write run inside the step's graph
                out = self.update()
                self._step_target()
        else:
            out = self._unfused()
        if self.beta_scheduler is not None:
            self.beta_scheduler.step()
        if sweep is not None:
            logs.update({f"sweep/{key}": value for key, value in sweep.items()})
        self.last_output = out
        return logs

    def _step_target(self) -> None:
        """The target update, unless the step's graph ran it (:attr:`FusedStep.updates_target`)."""
        if not self.update.updates_target:
            self.agent.target_updater.step()

    def _unfused(self) -> Any:
        """Sample, learn, write the priorities: three calls (the buffer's, the step's, the buffer's)."""
        update = cast(GradientStep | FusedStep, self.update)
        with timeit("sample"):
            batch = self.replay.sample()
            if self.device.type != "cpu":  # the memory is on the CPU; TensorDict.to walks every entry
                batch = batch.to(self.device)
        with timeit("learner"):
            out = update(batch)  # loss -> backward -> clip -> optimizer step (update.py)
            self._step_target()
        with timeit("priority_update"):
            self.replay.update_tensordict_priority(batch)
        return out
