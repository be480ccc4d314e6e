"""What a compiled step read from Python when it was traced, checked at each call where dynamo's
own guards on it are filtered out (``compile.guards=tensors``).

Dynamo bakes every plain Python value its trace reads (Adam's ``lr``, the clip, PER's ``alpha``,
a module's ``training`` flag) into the graph and guards the graph with a check per value and per
object on the path to it (on the default run's step, about two thousand), most of them on the
structure of TorchRL's loss and of tensordict (types, ``hasattr``, identities, lengths). With
``compile.guards=all`` (the default) dynamo runs them all and re-traces when one fails. With
``compile.guards=tensors`` the graph keeps dynamo's guards on tensors (shape, dtype, device,
strides; the parameters' included), on the global state (grad mode, default device, deterministic
algorithms) and its equality guards, and drops the structural ones
(:func:`keep_tensor_and_state_guards`); the step then checks, before each call and before it
changes anything, what it read when traced (:class:`TracedValues`):

* every plain value (``bool``, ``int``, ``float``, ``str``, ``None`` and tuples of them) held by
  the loss's modules, the optimiser's parameter groups and the step's own settings;
* the identity of every module, parameter, buffer and object they hold, and the length of every
  list and dict among them (a hook, a parameter group, a parameter added).

They are read after the step's first call, which traced the graph: what that call cached lazily
(TorchRL's loss keys, SAC's target-entropy buffer) is the run's state from then on (dynamo's full
guards would re-trace once for it). A change is refused in one line that names the value, as
read and as now, and the fix; the step, the sampler and the RNG are as before (the
:class:`~.learner.Learner` checks before the replay schedule), and once the value is put back the
next call runs. What the check does not see: a change inside an object that is not a module, a dict or a list
(a TensorDict's own fields, a global of another library), which dynamo's full guards would have
re-traced for. Hence the default stays ``all``; ``tensors`` is for a run whose learner nothing
changes after the first step, which the trainers' own runs are.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from operator import getitem
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_impper.replay.checks import OptionError
from torchrl_impper.trainers.config import GUARD_CHOICES

# dynamo's guards kept under compile.guards=tensors: tensors, the global state, shapes, equalities
KEPT_GUARDS = frozenset(
    {
        "TENSOR_MATCH",
        "SHAPE_ENV",
        "GLOBAL_STATE",
        "GRAD_MODE",
        "DEFAULT_DEVICE",
        "TORCH_FUNCTION_STATE",
        "DETERMINISTIC_ALGORITHMS",
        "AUTOGRAD_SAVED_TENSORS_HOOKS",
        "EQUALS_MATCH",
        "DUPLICATE_INPUT",
    }
)
_PLAIN = (bool, int, float, str, type(None))
_MODULE_DICTS = ("._modules", "._parameters", "._buffers")  # labelled as attributes: loss.value_network


def keep_tensor_and_state_guards(entries: list[Any]) -> list[bool]:
    """``torch.compile``'s ``guard_filter_fn``: keeps the guards of :data:`KEPT_GUARDS`."""
    return [entry.guard_type in KEPT_GUARDS for entry in entries]


def compile_options(guards: str) -> dict[str, Any] | None:
    """``torch.compile``'s ``options`` for ``compile.guards`` (``None``: dynamo's defaults)."""
    if guards not in GUARD_CHOICES:
        raise OptionError(
            "guards", f"guards must be one of {', '.join(GUARD_CHOICES)}, got guards={guards!r}."
        )
    return {"guard_filter_fn": keep_tensor_and_state_guards} if guards == "tensors" else None


def compile_graph(fn: Callable[..., Any], *, mode: str | None, guards: str) -> Callable[..., Any]:
    """``torch.compile(fn, fullgraph=True)`` in ``mode``, with the guards of ``guards``
    (``torch.compile`` takes a mode or options, not both: a mode's options are merged in)."""
    options = compile_options(guards)
    if options is not None and mode is not None:
        options, mode = {**torch._inductor.list_mode_options(mode), **options}, None
    return torch.compile(fn, fullgraph=True, mode=mode, options=options)


def _plain(value: Any) -> bool:
    return type(value) in _PLAIN or (type(value) is tuple and all(_plain(item) for item in value))


class TracedValueChanged(ValueError):
    """A value the compiled step read when traced has changed (:class:`TracedValues`)."""


class TracedValues:
    """The plain values, identities and lengths reachable from ``roots``, read at :meth:`fix` and
    compared at each :meth:`check`.

    ``roots()`` gives ``(label, object)`` pairs, or ``(label, mapping, keys)`` for only those keys
    of a mapping (a sampler's ``__dict__`` holds values that change every step, like its annealed
    ``beta``, beside the ones a graph reads). A root is walked through: a module's ``__dict__``
    (its settings, its ``_modules``, its ``_parameters`` and ``_buffers``, its hook dicts; not
    the ``__dict__``'s own size, as modules cache lazily, nor a ``TensorDictParams``, whose leaves
    are tensors), a dict's and a list's items; a module reached again is not walked twice. A
    tensor's values are left to dynamo's tensor guards (a parameter is held by identity too); any
    other object is held by identity only.

    >>> import torch
    >>> opt = torch.optim.Adam(torch.nn.Linear(2, 1).parameters(), lr=1e-3)
    >>> traced = TracedValues(lambda: [("optimizer.param_groups", opt.param_groups)])
    >>> traced.fix()
    >>> opt.param_groups[0]["lr"] = 1e-2
    >>> try:
    ...     traced.check()
    ... except TracedValueChanged as err:
    ...     print(str(err).split(": compile")[0])
    optimizer.param_groups[0]['lr'] was 0.001 at the compiled step's first call and is 0.01 now
    >>> opt.param_groups[0]["lr"] = 1e-3  # put back: the next check passes
    >>> traced.check()
    """

    def __init__(
        self,
        roots: Callable[[], Iterable[tuple[Any, ...]]],
        *,
        skip: tuple[str, ...] = (),
        active: bool = True,
    ) -> None:
        self.roots = roots
        self.skip = frozenset(skip)  # attribute names not held (set for every call by the caller)
        self.active = active  # False (compile.guards=all): dynamo's guards check; these calls do nothing
        self.fixed = False
        self._checked = False  # a check() passed since the last verify()
        self._held: list[tuple[str, Any, Any]] = []  # (label, container, key): a value or an object
        self._sizes: list[tuple[str, Any]] = []  # a dict or list held by its length
        self._nodes: tuple[Any, ...] = ()  # the containers, keys and sized of _held and _sizes,
        self._keys: tuple[Any, ...] = ()  # as tuples for map()
        self._sized: tuple[Any, ...] = ()
        self._traced: tuple[tuple[Any, ...], tuple[int, ...]] = ((), ())

    def fix(self) -> None:
        """Reads what the roots hold now: the values a trace at this moment sees."""
        self._held, self._sizes = [], []
        walked: set[int] = set()
        for label, root, *keys in self.roots():
            if keys:
                self._entries(label, root, keys[0], False, None)
            else:
                self._walk(label, root, walked)
        self._nodes = tuple(node for _, node, _ in self._held)
        self._keys = tuple(key for _, _, key in self._held)
        self._sized = tuple(node for _, node in self._sizes)
        self._traced = self._read()
        self.fixed = True

    def _walk(self, label: str, node: Any, walked: set[int]) -> None:
        attributes = isinstance(node, torch.nn.Module)  # its __dict__, labelled as attributes
        if attributes:
            if id(node) in walked or isinstance(node, TensorDictBase):  # TensorDictParams: its leaves
                return  # are tensors, and its own fields (the last op) change within a call
            walked.add(id(node))
            node = vars(node)  # its size is not held: modules cache lazily (TorchRL's _in_keys)
        elif isinstance(node, Mapping | list):
            self._sizes.append((label, node))
        else:
            return
        keys = list(node.keys()) if isinstance(node, Mapping) else range(len(node))
        self._entries(label, node, keys, attributes, walked)

    def _entries(
        self, label: str, node: Any, keys: Iterable[Any], attributes: bool, walked: set[int] | None
    ) -> None:
        """Holds ``node[key]`` for each key: a plain value, or an object (walked on if ``walked``)."""
        for key in keys:
            if key in self.skip:
                continue
            value = node[key]
            where = f"{label}.{key}" if attributes or label.endswith(_MODULE_DICTS) else f"{label}[{key!r}]"
            where = where.replace("._modules.", ".").replace("._parameters.", ".").replace("._buffers.", ".")
            if _plain(value):
                self._held.append((where, node, key))
            elif not isinstance(value, torch.Tensor) or isinstance(value, torch.nn.Parameter):
                self._held.append((where, node, key))
                if walked is not None:
                    self._walk(where, value, walked)

    def _read(self) -> tuple[tuple[Any, ...], tuple[int, ...]]:
        """What is held now: the plain values and the objects (in one tuple, read in C by ``map``;
        a tuple compares identity before equality) and the sizes."""
        return tuple(map(getitem, self._nodes, self._keys)), tuple(map(len, self._sized))

    def after_call(self) -> None:
        """After a call of the graph: :meth:`fix` at the first (the trace has run; what it cached
        lazily is kept)."""
        if self.active and not self.fixed:
            self.fix()

    def check(self) -> None:
        """Raises :class:`TracedValueChanged` naming the first change since :meth:`fix` (nothing
        to check before it)."""
        if not (self.active and self.fixed):
            return
        try:
            same = self._read() == self._traced
        except Exception:  # a key gone, or an object whose == is not a bool (a TensorDict's)
            same = False
        if not same:
            raise TracedValueChanged(self._change())
        self._checked = True

    def verify(self) -> None:
        """Before a call of the graph: :meth:`check`, unless a check passed since the last call
        (a caller that checks before changing anything, like the :class:`~.learner.Learner`
        before the replay schedule, spares the call a second one)."""
        if not self._checked:
            self.check()
        self._checked = False

    def _change(self) -> str:
        held, sizes = self._traced
        for (label, node), size in zip(self._sizes, sizes, strict=True):
            if len(node) != size:
                return self._message(label, f"held {size} items", f"holds {len(node)}")
        for (label, node, key), was in zip(self._held, held, strict=True):
            if key not in (node if isinstance(node, Mapping) else range(len(node))):
                return self._message(label, "was there", "is gone")
            now = node[key]
            if now is not was and (not _plain(was) or [now] != [was]):
                plain = _plain(was) and _plain(now)
                return self._message(
                    label,
                    f"was {was!r}" if plain else "held one object",
                    f"is {now!r}" if plain else "holds another",
                )
        raise AssertionError("TracedValues found a change it cannot name")

    @staticmethod
    def _message(label: str, was: str, now: str) -> str:
        return (
            f"{label} {was} at the compiled step's first call and {now} now: compile.guards=tensors "
            "does not re-trace; put it back, or build the step again, or use compile.guards=all."
        )
