"""A stop signal during ``torch.compile`` (issue #46): the run's signal handler ends a gradient step
whose graph is being compiled at once, instead of waiting out the compile (6-62 s here, docs/training.md).

A compile runs inside a gradient step, after the step's schedule (Imp-PER's sweep) and its random
draws: the step's state is half-made when the signal comes, so it is not saved. The run resumes
from its newest checkpoint instead, and to make that the state just before the step in the usual
case, the run writes a checkpoint before its first gradient step in each process (the one that
compiles the step's graphs): a stop during that compile loses nothing. A later compile (a
recompile) resumes from the newest checkpoint, at most ``checkpoint.every_frames`` back; the
resume is exact either way.
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any

from torchrl_impper._torchrl_compat import compile_watch


class CompileStopped(BaseException):
    """Raised by the run's signal handler inside a gradient step that ``torch.compile`` is
    compiling. A ``BaseException``, as ``KeyboardInterrupt`` is, so that no ``except Exception``
    between the handler and the run (dynamo's, Inductor's) takes it for an error."""


class CompileStop:
    """Knows whether ``torch.compile`` is compiling inside a gradient step, for the signal handler.

    Args:
        enabled: the run compiles (``compile.compile``); when false nothing is watched and
            :meth:`first_step_due` is false.
    """

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.compiled = False  # a gradient step of this process has finished (its graphs are made)
        self._compiling = 0  # dynamo's compiles under way (start callbacks minus end callbacks)
        self._in_step = False

    def watch(self) -> Any:
        """A context in which dynamo's compiles are counted (nothing when not enabled)."""
        return compile_watch(self._started, self._ended) if self.enabled else nullcontext()

    def _started(self) -> None:
        self._compiling += 1

    def _ended(self) -> None:
        self._compiling = max(0, self._compiling - 1)

    @property
    def first_step_due(self) -> bool:
        """The next gradient step is this process's first, which compiles."""
        return self.enabled and not self.compiled

    def __enter__(self) -> CompileStop:
        """``with compile_stop:`` marks a gradient step: a signal during a compile inside it raises
        :class:`CompileStopped`. (A class's ``__enter__``/``__exit__``, not a generator: it runs
        every step.)"""
        self._in_step = True
        return self

    def __exit__(self, kind: type[BaseException] | None, *rest: Any) -> None:
        self._in_step = False
        if kind is None:
            self.compiled = self.enabled

    def raise_if_compiling(self, signum: int) -> None:
        """Called by the signal handler (after the stop is noted): ends the step being compiled."""
        if self._in_step and self._compiling:
            self._compiling = 0  # the compile's end callback may not run before the run ends
            raise CompileStopped(signum)
