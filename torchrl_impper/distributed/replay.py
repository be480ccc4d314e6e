"""The replay memory as a Ray actor, through TorchRL's own Ray service backend.

``ReplayService(storage=..., sampler=..., writer=..., service_backend="ray")`` (what
``trainers/build.py`` does with the constructors of ``configs/replay/<scheme>.yaml``, and
``make_replay_buffer(..., buffer_class=ReplayService, buffer_options={"service_backend": "ray"})``)
returns TorchRL's :class:`~torchrl.data.RayReplayBuffer`: storage, sampler (e.g.
:class:`ImpPERSampler`) and :class:`TimestampWriter` are built *inside* one actor, so the
timestamps, the clock and the sum model live with the data and every writer (the learner, or each
collector worker through ``RayReplayBuffer.client()``) is stamped by the same clock, in the order
the actor receives the writes. ``sample``, ``extend``, ``update_tensordict_priority``,
``state_dict`` and ``load_state_dict`` are TorchRL's remote calls.

What TorchRL does not forward is the sampler itself: a Ray actor exposes the methods of its
class only, and ``sampler`` is an attribute. :class:`ReplayService` adds the methods that reach
it, and :class:`RemoteReplayBuffer` gives the learner ``.sampler`` and ``.storage`` views built on
them, so the schedules (sweep, refit, predict), TorchRL's ``LinearScheduler`` (beta) and the
trainer's diagnostics run unchanged, and ``dump``/``load`` that write and read the local buffer's
checkpoint format on the learner's disk. The sampler handle has exactly the remote sampler's
attributes: ``hasattr(replay.sampler, "beta")`` is false for a remote ``RandomSampler``, as it is
locally. A sweep reads the memory through the buffer's ``__getitem__`` (the actor applies the
buffer's transform), so the learner's copy of the transform is empty.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from torchrl.data import ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.envs import Compose

from torchrl_impper._torchrl_compat import restore_last_cursor


class ReplayService(TensorDictReplayBuffer):
    """The buffer class the Ray actor hosts: a ``TensorDictReplayBuffer`` whose sampler can be
    called remotely."""

    def __repr__(self) -> str:
        """One line. Ray names an actor's log lines after the first line of its ``repr`` and prints
        the other lines as log output: TorchRL's buffer ``repr`` (storage, sampler, writer) came
        out as about 35 lines of object dump in every Ray-mode run."""
        return f"{type(self).__name__}({type(self.sampler).__name__}, capacity={self.storage.max_size})"

    def sampler_call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Returns ``getattr(self.sampler, name)(*args, **kwargs)``."""
        return getattr(self.sampler, name)(*args, **kwargs)

    def sampler_attribute(self, name: str, *value: Any) -> Any:
        """Reads the sampler's attribute ``name``, or sets it to the one optional ``value``."""
        if value:
            setattr(self.sampler, name, *value)
            return None
        return getattr(self.sampler, name)

    def sampler_type(self) -> type:
        return type(self.sampler)

    def sampler_member(self, name: str) -> str | None:
        """``"method"``, ``"value"``, or ``None`` when the sampler has no attribute ``name``."""
        if not hasattr(self.sampler, name):
            return None
        return "method" if inspect.ismethod(getattr(self.sampler, name)) else "value"


class RemoteSampler(Sampler):
    """The learner's handle on the sampler in the replay actor (one round trip per call).

    A TorchRL ``Sampler`` so that TorchRL's ``LinearScheduler`` anneals its ``beta``;
    ``sampler_type`` is the class of the remote sampler, which :class:`ImpPERSchedule` checks.
    Drawing stays in the actor (``replay.sample()``). Any other public attribute is the remote
    sampler's: a method (``refit``, ``predict``, ``diagnostics``) becomes a remote call, a value
    (``beta``, ``clock``, ``stored_sum``) a remote read, and a missing one an ``AttributeError``.
    """

    def __init__(self, client: Any) -> None:
        self._client = client
        self._members: dict[str, str | None] = {}  # name -> "method" | "value" | None, asked once
        self.sampler_type = client.sampler_type()

    def _call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        return self._client.sampler_call(name, *args, **kwargs)

    def sample(self, storage: Any, batch_size: int) -> tuple[Any, dict]:
        raise TypeError("the remote sampler draws inside the replay actor: call replay.sample()")

    def update_priority(self, index: Any, priority: Any, **kwargs: Any) -> None:
        return self._call("update_priority", index, priority, **kwargs)

    def mark_update(self, index: Any, **kwargs: Any) -> None:
        return self._call("mark_update", index, **kwargs)

    def state_dict(self) -> dict[str, Any]:
        return self._call("state_dict")

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return self._call("load_state_dict", state_dict)

    def _empty(self) -> None:
        return self._call("_empty")

    def dumps(self, path: Any) -> None:
        return self._call("dumps", path)

    def loads(self, path: Any) -> None:
        return self._call("loads", path)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._members:
            self._members[name] = self._client.sampler_member(name)
        member = self._members[name]
        if member is None:
            raise AttributeError(f"the remote {self.sampler_type.__name__} has no attribute {name!r}")
        if member == "method":
            return partial(self._call, name)
        return self._client.sampler_attribute(name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_") or name == "sampler_type":
            object.__setattr__(self, name, value)
        else:
            self._client.sampler_attribute(name, value)


class RemoteStorage:
    """``len`` and ``get`` of the actor's storage, what a sweep reads."""

    def __init__(self, client: Any) -> None:
        self._client = client

    def __len__(self) -> int:
        return len(self._client)

    def get(self, index: Any) -> Any:
        return self._client[index]


class RemoteReplayBuffer:
    """The learner's view of a :class:`~torchrl.data.RayReplayBuffer` hosting a
    :class:`ReplayService`: TorchRL's owner object plus ``sampler``, ``storage`` and
    ``transform`` as the local buffer has them, and ``dump``/``load`` in the local format.

    Args:
        service: the ``RayReplayBuffer``.
        make_local: builds an empty local buffer of the same kind and options.

    Every other attribute (``sample``, ``extend``, ``update_tensordict_priority``,
    ``update_priority``, ``state_dict``, ``load_state_dict``, ``empty``, ``client``,
    ``write_count``, ``shutdown``) is the owner's.
    """

    def __init__(self, service: Any, make_local: Callable[[], ReplayBuffer]) -> None:
        self.service = service
        self.make_local = make_local
        client = service.client()
        self.sampler = RemoteSampler(client)
        self.storage = RemoteStorage(client)
        self.transform = Compose()

    def dump(self, path: str | Path) -> None:
        """Fetches the actor's whole state (storage, sampler with its timestamps and sum model,
        writer, RNG) into a local twin and lets TorchRL dump the twin: a checkpoint on the
        learner's disk, in the same format as a local run's, whichever node hosts the actor."""
        twin = self.make_local()
        twin.load_state_dict(self.service.state_dict())
        restore_last_cursor(twin.storage, twin.writer)
        twin.dump(path)

    def load(self, path: str | Path) -> None:
        """Loads a dump (from a local or a Ray run) into a local twin and pushes its state into
        the actor."""
        twin = self.make_local()
        twin.load(path)
        self.service.load_state_dict(twin.state_dict())

    def __len__(self) -> int:
        return len(self.service)

    def __getattr__(self, name: str) -> Any:
        if name == "service":  # not set yet (e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.service, name)
