"""The off-policy loop shared by DQN, DDPG, TD3 and SAC; :mod:`.build` makes the parts it runs.

One iteration, in the data path's order::

    collector batch -> extend_in_place(replay, batch)   # rb.extend's writer and sampler calls;
                                                        # TimestampWriter stamps the batch
    for each gradient step: learner.step()    # schedule, draw, loss, optimiser, target, priorities
                                              # (:mod:`.learner`)

The loop is the same in every mode: with ``collector.backend=ray`` and ``replay.backend=ray`` the
parts are TorchRL Ray workers and a replay actor (:mod:`torchrl_impper.distributed`), built by
:mod:`.build`, and a batch the workers wrote into the actor themselves arrives as ``None``.

Checkpoints (:mod:`.checkpoints`): ``resume=true`` restores the newest checkpoint that loads,
says which ones it skipped and why, and cuts the metric CSVs back to that checkpoint's frame. An
error while training is re-raised as :class:`TrainingError`, whose message names the frame count
and the last good checkpoint; its full traceback goes to ``<run_dir>/train.log``.

Timings per part come from TorchRL's ``timeit`` (``time/sample``, ``time/priority_update``,
``time/learner``, ``time/sum_model``, ``time/collect``: seconds per call).
"""

from __future__ import annotations

import math
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import torch
from torchrl import timeit
from torchrl.checkpoint import Checkpoint, GlobalRNGState
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.record.loggers import get_logger

from torchrl_impper._console import labelled
from torchrl_impper.analysis.machine import rss_bytes
from torchrl_impper.distributed.runtime import CollectorWorkerError
from torchrl_impper.replay.schedule import SweepStopped
from torchrl_impper.replay.writer import extend_in_place
from torchrl_impper.trainers.build import build
from torchrl_impper.trainers.checkpoints import METRICS, RunCheckpoints, checkpoint_components, last_logged
from torchrl_impper.trainers.compile_stop import CompileStop, CompileStopped
from torchrl_impper.trainers.evaluation import Episode, EvaluationStopped, greedy_episode
from torchrl_impper.trainers.fused_step import CompileClocks
from torchrl_impper.trainers.learner import Learner
from torchrl_impper.trainers.parts import Parts
from torchrl_impper.trainers.progress import Progress, budget_line
from torchrl_impper.trainers.resume import (
    RUN_LOG,
    finished_message,
    finished_run,
    held_run_problem,
    write_finished,
)


def report(run_dir: Path, message: str) -> None:
    """Prints ``message`` (after a sweep job's ``[job N]`` label) and appends it to
    ``<run_dir>/train.log`` (Hydra's log file of the run)."""
    # one write of the line and its newline: a parallel sweep's jobs share the terminal, and
    # print's two writes (the text, then the end) can interleave with another job's
    sys.stdout.write(labelled(message) + "\n")
    sys.stdout.flush()
    with (Path(run_dir) / RUN_LOG).open("a") as log:
        log.write(message + "\n")


class TrainingError(RuntimeError):
    """Training stopped on an error (the cause is chained); the message names the frame count
    and the checkpoint that holds the last good state, or says that there is none."""


@dataclass(frozen=True)
class Cadence:
    """The config values the loop reads on every batch, read once from the config (an OmegaConf
    read is a chain of Python calls, which a run of one frame per batch would pay a dozen times a
    frame)."""

    total_frames: int
    frames_per_batch: int
    init_random_frames: int
    updates_per_batch: int
    log_every: int
    eval_every: int
    checkpoint_every: int  # 0: only at the end and on a signal

    @classmethod
    def of(cls, cfg: Any) -> Cadence:
        col = cfg.collector
        return cls(
            total_frames=int(col.total_frames),
            frames_per_batch=int(col.frames_per_batch),
            init_random_frames=int(col.init_random_frames),
            updates_per_batch=int(col.updates_per_batch),
            log_every=int(cfg.logger.every_frames),
            eval_every=int(cfg.eval.every_frames),
            checkpoint_every=int(cfg.checkpoint.every_frames),
        )


class Counters:
    def __init__(self) -> None:
        self.frames = 0
        self.updates = 0
        self.evaluations = 0
        self.train_seconds = 0.0  # wall-clock of the run so far, evaluations excluded
        self.unfinished_evaluation = 0  # 1: a stop dropped the evaluation due at `frames`; resume runs it
        self.pending_updates = 0  # the gradient steps of the batch at `frames` a sweep given up left

    def state_dict(self) -> dict[str, float]:
        return dict(vars(self))

    def load_state_dict(self, state: dict[str, float]) -> None:
        vars(self).update(state)


class Run:
    """Drives a run (collect, learn, log, evaluate, checkpoint, stop) over the parts
    :func:`~torchrl_impper.trainers.build.build` makes from ``cfg`` (or over ``parts`` built
    elsewhere); its :attr:`learner` does each gradient step. ``run_dir`` receives the metrics
    (``logs/``), the checkpoints (``checkpoints/``) and, if training fails, the traceback
    (``train.log``).

    **Hooks**, in the manner of Stable-Baselines3's callbacks: lists of callables, each called
    with the run and what just happened, in the order appended:

    ========== ================================ ==============================================
    hook       called                           with
    ========== ================================ ==============================================
    on_batch   after each collector batch       the batch's logs (after its log, evaluation and
               (:meth:`iteration`)              checkpoint on cadence)
    on_log     each time metrics are written    the metrics written at ``counters.frames``
    on_eval    after each finished evaluation   its mean greedy return
    on_stop    once, as :meth:`train` returns   its result (``done``, ``solved``, ``stopped``);
               (not for a run finished before)  not called when it raises
    ========== ================================ ==============================================

    A hook stops the run by calling :meth:`request_stop` (the run stops as for SIGTERM: at the end
    of the batch, with a checkpoint). An error a hook raises in the loop is an error while
    training (:class:`TrainingError`, the traceback in ``train.log``)."""

    def __init__(self, cfg: Any, run_dir: Path, parts: Parts | None = None) -> None:
        self.cfg = cfg
        self.cadence = Cadence.of(cfg)
        self.run_dir = Path(run_dir)
        self._use(build(cfg) if parts is None else parts)
        self.logger = get_logger(
            cfg.logger.backend,
            logger_name=str(self.run_dir / "logs"),
            experiment_name="metrics",
            **({"project": cfg.logger.project} if cfg.logger.backend == "wandb" else {}),
        )
        self.checkpoints = RunCheckpoints(
            self.run_dir, cfg.checkpoint.keep_last, self.say, trust_pickle=cfg.checkpoint.trust_pickle
        )
        self.last_good_checkpoint: Path | None = None  # the last one this run wrote or resumed from
        self._good_state: tuple[int, int] | None = None  # its (frames, gradient steps)
        self._stop_signal: int | None = None
        self._compile_stop = CompileStop(bool(cfg.compile.compile))
        self._stopped_in_compile = False  # a stop ended a step inside torch.compile: nothing saved since
        self.last_eval_return = self.last_train_return = float("nan")
        self.on_batch: list[Callable[[Run, dict[str, float]], None]] = []
        self.on_log: list[Callable[[Run, dict[str, float]], None]] = []
        self.on_eval: list[Callable[[Run, float], None]] = []
        self.on_stop: list[Callable[[Run, dict[str, Any]], None]] = []
        # the cadence (start_cadence sets them): the next frame of each, and the train-time clock
        self._next: dict[str, float] = {}
        self._clock = time.perf_counter()

    def _use(self, parts: Parts) -> None:
        """Runs ``parts`` from now on, with fresh counters and a checkpoint over both."""
        self.parts = parts
        self.device, self.env, self.eval_env = parts.device, parts.env, parts.eval_env
        self.agent, self.update, self.replay = parts.agent, parts.update, parts.replay
        self.schedule = parts.schedule
        self.schedule.stopped = lambda: self._stop_signal is not None  # between a sweep's batches
        self.beta_scheduler, self.collector = parts.beta_scheduler, parts.collection.collector
        self.learner = Learner(parts)
        self.counters = Counters()
        self.checkpoint = Checkpoint(**checkpoint_components(parts), counters=self.counters)

    def say(self, message: str) -> None:
        report(self.run_dir, message)

    def close(self) -> None:
        """Stops the collector and, in Ray mode, the replay actor (and a Ray it started)."""
        self.parts.close()

    # ----------------------------------------------------------------------------- steps
    def train_step(self) -> dict[str, float]:
        """One gradient step (:meth:`Learner.step <.learner.Learner.step>`), counted; returns
        sweep diagnostics on sweep steps."""
        logs = self.learner.step()
        self.counters.updates += 1
        return logs

    @torch.no_grad()
    def evaluate(self) -> float:
        """Mean greedy return over ``eval.episodes`` episodes of at most ``eval.max_steps`` steps,
        each streamed (:func:`~.evaluation.greedy_episode`: memory independent of its length).
        Evaluation k reseeds the eval env with ``seed + eval.reseed_stride * k``, so the result
        does not depend on how often evaluation ran before.

        A stop signal between two steps raises :class:`~.evaluation.EvaluationStopped` with the
        evaluation count and the global RNG as they were before it, so that a checkpoint written
        then resumes into the same evaluation, exactly."""
        rng = GlobalRNGState()
        before = rng.state_dict()
        evaluation = self.counters.evaluations + 1
        self.eval_env.set_seed(self.cfg.seed + self.cfg.eval.reseed_stride * evaluation)
        returns = []
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for episode in range(self.cfg.eval.episodes):
                try:
                    returns.append(self._greedy_episode().reward)
                except EvaluationStopped as stop:
                    rng.load_state_dict(before)
                    raise EvaluationStopped(stop.steps, episodes=episode) from None
        self.counters.evaluations = evaluation
        return sum(returns) / len(returns)

    def _greedy_episode(self) -> Episode:
        """One greedy evaluation episode, given up between two steps once a stop signal arrived."""
        return greedy_episode(
            self.eval_env,
            self.agent.greedy_policy,
            self.cfg.eval.max_steps,
            self.device,
            stopped=lambda: self._stop_signal is not None,
        )

    def _log(self, metrics: dict[str, float]) -> None:
        """Writes the finite ``metrics`` at the frame count, then calls :attr:`on_log` with them."""
        written = {
            name: value for name, value in metrics.items() if value is not None and math.isfinite(value)
        }
        if not written:
            return
        for name, value in written.items():
            self.logger.log_scalar(name, value, step=self.counters.frames)
        for hook in self.on_log:
            hook(self, written)

    def _save(self) -> Path:
        """Saves a checkpoint (:meth:`~.checkpoints.RunCheckpoints.save`)."""
        path = self.checkpoints.save(self.checkpoint, self.counters.frames)
        self.last_good_checkpoint, self._good_state = path, (self.counters.frames, self.counters.updates)
        return path

    def resume(self) -> Path:
        """Restores the newest checkpoint in ``checkpoints/`` that verifies and loads, and returns
        its path (:meth:`~.checkpoints.RunCheckpoints.restore`: which ones are skipped and why,
        fresh parts after a failed load, the metric CSVs cut back to its frame). The last logged
        ``eval/return`` is the run's last greedy return until it evaluates again. Raises
        ``FileNotFoundError`` when no checkpoint loads."""
        path = self.checkpoints.restore(self._load, self._rebuild)
        note = self.parts.collection.after_resume(self.counters.frames)
        if note:
            self.say(note)
        evaluated = last_logged(self.run_dir / METRICS, "eval/return")
        if evaluated is not None:  # the return the run last reported, until it evaluates again
            self.last_eval_return = evaluated[1]
        self.last_good_checkpoint, self._good_state = path, (self.counters.frames, self.counters.updates)
        return path

    def _load(self, path: Path) -> int:
        self.checkpoint.load(path)
        return self.counters.frames

    def _rebuild(self) -> None:
        self.parts.close()
        self._use(build(self.cfg))

    def _failure(self, err: BaseException) -> str:
        """Appends ``err``'s traceback to ``train.log``; returns where training stands."""
        log = self.run_dir / RUN_LOG
        log.parent.mkdir(parents=True, exist_ok=True)
        where = f"at {self.counters.frames} frames ({self.counters.updates} gradient steps)"
        with log.open("a") as file:
            file.write(f"training failed {where}:\n{''.join(traceback.format_exception(err))}\n")
        good = self.last_good_checkpoint
        state = (
            f"the last good state is checkpoint {good} (continue with resume=true)"
            if good is not None
            else "no checkpoint holds a good state of this run"
        )
        return f"{where}: {type(err).__name__}: {err}; {state}; traceback in {log}"

    # ----------------------------------------------------------------------------- loop
    def train(self) -> dict[str, Any]:
        """Runs to ``collector.total_frames`` (or the solved threshold, or a signal) and returns
        the frames, the last greedy return and the status: ``done`` (the budget, evaluated at its
        end), ``solved`` or ``stopped`` (a signal, also under ``signal``; continue with
        ``resume=true``). A run that ends by its own rule (done, solved) is marked finished
        (``finished.json``); resuming it prints its result and changes nothing.

        SIGINT and SIGTERM stop the run at the end of the batch or between two evaluation steps
        (an unfinished evaluation is dropped, said, and run again on resume), with a checkpoint.

        A new run (``resume=false``) in a folder that holds one (checkpoints, metric logs, the
        finished marker) raises ``ValueError`` before anything is written. An error while
        training is re-raised as :class:`TrainingError` (the cause chained, its traceback in
        ``train.log``); errors of ``resume`` are not training errors and pass as they are.
        """
        cfg = self.cfg
        if cfg.resume:
            result = finished_run(self.run_dir)
            if result is not None:  # printed, not logged: nothing in the folder changes
                print(finished_message(self.run_dir, result), flush=True)
                return {**result, "finished_before": True}
            self.resume()
        else:
            problem = held_run_problem(self.run_dir, started=True)
            if problem:
                raise ValueError(problem)
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            with self._compile_stop.watch():
                if self.counters.frames >= cfg.collector.total_frames and not self.counters.pending_updates:
                    result = self._end_of_resumed_budget()
                else:
                    result = self._loop()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if result["status"] != "stopped":  # done and solved have just saved: a checkpoint is set
            write_finished(self.run_dir, {**result, "checkpoint": cast(Path, self.last_good_checkpoint).name})
        for hook in self.on_stop:
            hook(self, result)
        return result

    def compile_clocks(self) -> CompileClocks:
        """The clocks of what the run compiles: the learner's step, and the collector's act where
        it is compiled (DDPG's)."""
        clocks = {"the learner's step": self.update.compile_clock}
        act = self.agent.act
        if act is not None and act.compile_clock is not None:
            clocks["the policy's act"] = act.compile_clock
        return CompileClocks(clocks)

    def _loop(self) -> dict[str, Any]:
        """The loop of :meth:`train` over the collector's batches, after what a stop left undone
        (:meth:`_held_work`); returns :meth:`_result`."""
        cfg = self.cfg
        self.say(budget_line(cfg, self.counters.frames))
        progress = Progress(
            cfg.collector.total_frames,
            self.counters.frames,
            self.cadence.updates_per_batch,
            self.compile_clocks(),
            self.say,
            enabled=cfg.progress,
        )
        self.start_cadence()
        try:
            ending, evaluated_at = self._held_work()
            if ending is not None:
                return ending
            timeit.mark_start("collect")
            batches = (
                self.parts.collection.batches() if self.counters.frames < cfg.collector.total_frames else ()
            )
            for data in batches:
                timeit.mark_end("collect")
                logs = self.iteration(data)
                if "eval/return" in logs:
                    evaluated_at = self.counters.frames
                progress.after_batch(self.counters.updates, self.counters.frames, self._returns())
                ending = self._ending(logs)
                if ending is not None:
                    return ending
                timeit.mark_start("collect")
            if evaluated_at != self.counters.frames:  # the budget is spent: its end is evaluated
                self._log(self._evaluation())
                progress.show(self.counters.frames, self._returns())  # the bar's last: the end line's return
            return self._budget_end()
        except CollectorWorkerError as err:  # the learner's state is intact: save it
            self._failure(err)
            raise CollectorWorkerError(
                f"{err} at {self.counters.frames} frames; the replay buffer and learner are intact: "
                f"checkpoint {self._save()}; continue with resume=true"
            ) from err
        except Exception as err:
            raise TrainingError(f"training failed {self._failure(err)}") from err
        finally:
            progress.close()
            self.collector.shutdown()

    def _returns(self) -> tuple[float, float]:
        """The last training and greedy returns, as the progress bar shows them."""
        return self.last_train_return, self.last_eval_return

    def _held_work(self) -> tuple[dict[str, Any] | None, int | None]:
        """What a stop left undone at the checkpoint's frame, run first on resume as the run would
        have: the batch's gradient steps from the sweep given up and its cadence, or the
        evaluation dropped. Returns the run's result if it ends there, and the frame evaluated."""
        if self.counters.pending_updates:
            first = self.cadence.updates_per_batch - self.counters.pending_updates
            logs = self._learn_and_report({}, first)
        elif self.counters.unfinished_evaluation:
            logs = self._evaluation()
            self._log(logs)
        else:
            return None, None
        return self._ending(logs), self.counters.frames if "eval/return" in logs else None

    def _result(self, status: str) -> dict[str, Any]:
        result = {"status": status, "frames": self.counters.frames, "eval_return": self.last_eval_return}
        return {**result, "signal": self._stop_signal} if status == "stopped" else result

    def _ending(self, logs: dict[str, float]) -> dict[str, Any] | None:
        """The result when the run ends here (a stop signal, ``eval.stop_return`` reached), its
        checkpoint saved and its line said; ``None`` when it goes on."""
        message = self._stop_message(logs)
        if message is None:
            return None
        self.say(message)
        return self._result("stopped" if self._stop_signal is not None else "solved")

    def _budget_end(self) -> dict[str, Any]:
        """The end of the budget, evaluated: saved as ``done``, or, when a stop dropped that
        evaluation, as the stop (``stopped``; the resumed run evaluates it)."""
        if self.counters.unfinished_evaluation:
            self.say(self._stopped())
            return self._result("stopped")
        self._save()
        return self._result("done")

    def _end_of_resumed_budget(self) -> dict[str, Any]:
        """What is left of a run resumed at its budget: the evaluation of its end (unless its logs
        hold it) and the checkpoint of :meth:`_budget_end`."""
        self._clock = time.perf_counter()
        evaluated = last_logged(self.run_dir / METRICS, "eval/return")
        if evaluated is None or evaluated[0] != self.counters.frames or self.counters.unfinished_evaluation:
            self._log(self._evaluation())
        return self._budget_end()

    def _evaluation(self) -> dict[str, float]:
        """Evaluates now, the clock of ``time/train_seconds`` paused; returns ``time/train_seconds``
        and ``eval/return`` to log at this frame. A stop signal during it drops it, says so in one
        line and returns nothing to log; ``counters.unfinished_evaluation`` then tells a resume
        from the stop's checkpoint to run it first."""
        self.counters.train_seconds += time.perf_counter() - self._clock
        try:
            self.last_eval_return = self.evaluate()
        except EvaluationStopped as stop:
            self.counters.unfinished_evaluation = 1
            self.say(
                f"evaluation at {self.counters.frames} frames dropped unfinished by signal "
                f"{self._stop_signal} (after {stop}); it runs again on resume"
            )
            return {}
        finally:
            self._clock = time.perf_counter()
        self.counters.unfinished_evaluation = 0
        for hook in self.on_eval:
            hook(self, self.last_eval_return)
        return {"time/train_seconds": self.counters.train_seconds, "eval/return": self.last_eval_return}

    def start_cadence(self) -> None:
        """Sets the next log, evaluation and checkpoint frames from the counters and starts the
        clocks, as :meth:`train` does before its first batch (a script that feeds batches to
        :meth:`iteration` itself, such as ``scripts/benchmarks/bench_speed.py``, calls it first). A batch
        a stop held (``counters.pending_updates``) has not yet run its cadence: it counts from the
        frame before it."""
        c = self.cadence
        since = self.counters.frames - (c.frames_per_batch if self.counters.pending_updates else 0)
        self._next = {
            name: _next_multiple(since, every)
            for name, every in (
                ("log", c.log_every),
                ("eval", c.eval_every),
                ("checkpoint", c.checkpoint_every),
            )
        }
        self._clock = time.perf_counter()

    def iteration(self, data) -> dict[str, float]:
        """Stores one collector batch, trains on it, logs, evaluates and checkpoints on cadence,
        then calls each of :attr:`on_batch` with the trainer and the batch's logs; returns the logs.
        :meth:`train` calls it once per batch; a script that feeds batches itself calls
        :meth:`start_cadence` first.

        ``data`` is ``None`` when Ray workers wrote the batch into the replay actor themselves.
        """
        cadence, logs = self.cadence, {}
        frames = cadence.frames_per_batch if data is None else data.numel()
        if data is not None:
            extend_in_place(self.replay, data)  # [T] or [num_envs, T]: the writer stores it time-major
        self.counters.frames += frames
        self.agent.exploration_step(frames)
        finished = None if data is None else data["next", "done"].squeeze(-1)
        if finished is not None and finished.any():
            self.last_train_return = float(data["next", "episode_reward"][finished].mean())
            logs["train/episode_return"] = self.last_train_return
        logs = self._learn_and_report(logs, first_step=0)
        for hook in self.on_batch:
            hook(self, logs)
        return logs

    def _learn_and_report(self, logs: dict[str, float], first_step: int) -> dict[str, float]:
        """The batch's gradient steps from ``first_step`` on, then its logging, evaluation and
        checkpoint on cadence. A sweep given up for a stop (:class:`SweepStopped`) holds the batch
        at its step (:meth:`_hold_batch`); the resumed run goes on from there."""
        cadence = self.cadence
        if self.counters.frames > cadence.init_random_frames:
            log_due = self.counters.frames >= self._next["log"]
            last = cadence.updates_per_batch - 1
            for step in range(first_step, cadence.updates_per_batch):
                self.agent.loss.report_diagnostics = log_due and step == last
                if self._compile_stop.first_step_due:
                    self._save_before_compile(step)
                try:
                    with self._compile_stop:
                        logs.update(self.train_step())
                except SweepStopped as stop:
                    self._hold_batch(logs, step, stop)
                    return logs
                except CompileStopped:
                    self._give_up_compile(logs)
                    return logs
        self.counters.pending_updates = 0
        if self._due("log", cadence.log_every):
            logs.update(self._periodic_metrics())
        if self._due("eval", cadence.eval_every):
            logs.update(self._evaluation())
        self._log(logs)
        if cadence.checkpoint_every and self._due("checkpoint", cadence.checkpoint_every):
            self._save()
        return logs

    def _hold_batch(self, logs: dict[str, float], step: int, stop: SweepStopped) -> None:
        """Notes the batch's gradient steps from ``step`` on as pending (the step's schedule and
        the global RNG are as before it), logs its episode return now (the resumed run does not
        have the batch) and says so in one line."""
        self.counters.pending_updates = self.cadence.updates_per_batch - step
        self._log_episode_return(logs)
        self.say(
            f"sweep at gradient step {self.counters.updates + 1} given up by signal {self._stop_signal} "
            f"({stop}); the resumed run sweeps again and finishes the batch"
        )

    def _log_episode_return(self, logs: dict[str, float]) -> None:
        if "train/episode_return" in logs:
            self._log({"train/episode_return": logs["train/episode_return"]})

    def _save_before_compile(self, step: int) -> None:
        """Checkpoints the state before this process's first gradient step, the batch's steps from
        ``step`` on pending (as a sweep given up leaves them): a stop during the step's compile
        resumes from here (:mod:`~.compile_stop`). A resumed run that holds this state already
        writes nothing."""
        if self._good_state == (self.counters.frames, self.counters.updates):
            return
        held, self.counters.pending_updates = (
            self.counters.pending_updates,
            self.cadence.updates_per_batch - step,
        )
        try:
            self._save()
        finally:
            self.counters.pending_updates = held

    def _give_up_compile(self, logs: dict[str, float]) -> None:
        """A stop ended the step inside ``torch.compile``: its state is half-made and is not saved
        (:meth:`_stopped` names the newest checkpoint instead); the batch's episode return is
        logged now, as for a sweep given up."""
        self._stopped_in_compile = True
        self._log_episode_return(logs)
        self.say(
            f"torch.compile at gradient step {self.counters.updates + 1} given up by signal "
            f"{self._stop_signal}; the step's state is half-made, so nothing after the newest checkpoint "
            "is saved"
        )

    def _due(self, name: str, every: int) -> bool:
        if self.counters.frames < self._next[name]:
            return False
        self._next[name] += every
        return True

    def _stop_message(self, logs: dict[str, float]) -> str | None:
        """Saves and explains a stop by signal or by reaching ``eval.stop_return``."""
        if self._stop_signal is not None:
            return self._stopped()
        threshold = self.cfg.eval.stop_return if "eval/return" in logs else None
        if threshold is not None and logs["eval/return"] >= threshold:
            self._save()
            return (
                f"solved: greedy return {logs['eval/return']:.1f} >= {threshold} "
                f"at {self.counters.frames} frames; run folder {self.run_dir}"
            )
        return None

    def _stopped(self) -> str:
        """Saves the checkpoint of a stop by signal (after a compile given up, names the newest
        one instead); says where it is and how to resume."""
        resume = f"resume with impper-train hydra.run.dir={self.run_dir} resume=true"
        if self._stopped_in_compile:
            frames, _ = cast(tuple[int, int], self._good_state)  # the first step's checkpoint at least
            return (
                f"stopped by signal {self._stop_signal} at {self.counters.frames} frames, in torch.compile: "
                f"the newest checkpoint {self.last_good_checkpoint} ({frames} frames); {resume}"
            )
        where = f"stopped by signal {self._stop_signal} at {self.counters.frames} frames"
        return f"{where}: checkpoint {self._save()}; {resume}"

    def _periodic_metrics(self) -> dict[str, float]:
        metrics = {f"time/{key}": value for key, value in timeit.todict(percall=True).items()}
        timeit.erase()
        metrics.update({f"memory/{key}": float(value) for key, value in rss_bytes().items()})
        out = self.last_output
        if out is not None:
            metrics.update(
                {f"train/{key}": float(value.detach()) for key, value in out.items() if value.numel() == 1}
            )
        diagnostics = self.parts.diagnostics
        if diagnostics is not None:  # under the scheme's name: impper/predicted_sum, ...
            metrics.update(
                {f"{self.cfg.replay.name}/{key}": _scalar(value) for key, value in diagnostics().items()}
            )
        if self.beta_scheduler is not None:
            metrics["replay/beta"] = float(self.replay.sampler.beta)
        return metrics

    @property
    def stop_signal(self) -> int | None:
        """The signal that stopped the last ``train()`` early (SIGINT / SIGTERM), else ``None``."""
        return self._stop_signal

    def request_stop(self, signum: int = signal.SIGTERM) -> None:
        """Stops the run as the signal ``signum`` does: at the end of the batch, or between two
        evaluation steps or sweep batches, with a checkpoint (:meth:`train`)."""
        self._stop_signal = signum

    def log_at(self, frame: int | None = None) -> None:
        """Makes the next log due at ``frame`` (the batch that reaches it logs, and computes the
        loss's diagnostics at its last step); the cadence goes on from there. ``None``: back on
        the cadence, at the next multiple of ``logger.every_frames`` after the frame count."""
        self._next["log"] = (
            _next_multiple(self.counters.frames, self.cadence.log_every) if frame is None else frame
        )

    @property
    def last_output(self) -> Any:
        """The loss's output TensorDict of the last gradient step (``None`` before the first)."""
        return self.learner.last_output

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.request_stop(signum)
        self._compile_stop.raise_if_compiling(signum)  # a step being compiled ends now


def _scalar(value: Any) -> float:
    """A diagnostic as a number; a text value (a reason, e.g. Imp-PER's ``fallback``) is 1 while
    set and 0 while ``None``."""
    return float(value is not None) if value is None or isinstance(value, str) else float(value)


def _next_multiple(frames: int, every: int) -> float:
    return (frames // every + 1) * every if every else math.inf
