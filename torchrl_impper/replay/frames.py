"""``FrameStorage``: a replay storage that keeps each image frame once, as ``uint8``.

Today's image pipelines (``ToTensorImage`` + ``CatFrames(N)`` in the env) hand the buffer two
float32 stacks per transition, ``obs`` and ``("next", obs)``: ``2 N`` frames, ``4 x 4`` bytes a
pixel for Atari. This storage keeps **one** ``uint8`` frame per slot and rebuilds both stacks in
:meth:`~FrameStorage.get`, so ``rb.sample()``, a sweep's ``storage.get(slice)`` and any sampler
read exactly the float stacks the env produced (the rebuild is checked at write time, see below).

Layout. Write ``w = 0, 1, ...`` goes to slot ``w mod C``. An env's consecutive steps are ``E``
writes apart (``num_envs``: the writer stores ``[E, T]`` batches time-major). Let ``f_x`` be frame
``x`` of an episode (``f_0`` the reset frame), ``t`` the item's step in its episode
(``step_count``), ``n`` the n-step horizon and ``k`` the item's ``steps_to_next_obs`` (``k = n``
except where a done flag cuts the window; 1 without ``MultiStepTransform``). With ``CatFrames``'
``"same"`` padding (:math:`\\bar x = \\max(x, 0)`) the two stacks are

.. math::

    obs_t = (f_{\\overline{t-N+1}}, \\dots, f_t), \\qquad
    next_t = (f_{\\overline{t+k-N+1}}, \\dots, f_{t+k}).

Slot ``w`` keeps :math:`g_w = f_{t+k}`, the newest frame of its own ``next`` stack. Since
:math:`g` of step ``s`` is :math:`f_{\\min(s+n, T+1)}` (``T`` the last step), frame
:math:`f_x` with :math:`x \\ge n` is :math:`g` of step ``x - n``, ``j = t + n - x`` steps back
(``w - jE``). Only an episode's first ``n`` frames are nobody's ``g``: a slot with ``t < n`` also
keeps its own :math:`f_t` ("side frame" 0). Each slot stores, for its ``2N`` stack entries, a
reference ``(hops, which)``: ``which = -1`` reads ``g``, ``which = m >= 0`` reads side frame
``m`` of the slot ``hops`` steps back, two ``int8`` per entry kept beside the scalars (16 bytes a
slot for ``N = 4``). A slot's write position is not stored: after ``W`` writes, slot ``s`` holds
write :math:`s + C \\lfloor (W - 1 - s) / C \\rfloor`.

Checked at write time, before anything changes: every reference is resolved and its frame,
rebuilt as :meth:`~FrameStorage.get` rebuilds it (:math:`u / s` in float32), compared with the
incoming stack entry. A float comparison, so the check that an entry is a level :math:`u / s` and
the check that its reference holds :math:`u` are one pass; only the frames the slot keeps
(:math:`g`, an episode's first frames) and the entries that do not match are rounded to ``uint8``
(and refused if they are not levels). A frame that does not match (a broken link: interleaved
Ray workers, a missing ``step_count`` increment, an ``n_steps`` that does not match the
transform) is kept as an extra side frame of its own slot. So ``get`` returns the written stacks
bit for bit in every case; a mismatch only costs memory.

No slot is ever unsampleable: when slot ``w mod C`` is overwritten, frames that newer slots still
reference (at most ``H = n + N - 1`` steps back, so ``H E`` writes) are kept aside until the
references fall out of the memory. The sampler, the sweep and the sums of Imp-PER's estimator
therefore see only rebuildable slots, under every sampler, with no change to any of them.

Input: the stacks must be float values :math:`u / s` with integer :math:`u \\in [0, 255]`
(``scale`` :math:`s`: 255 for ``ToTensorImage`` frames quantized by
:class:`~torchrl_impper.envs.QuantizeFrames`, 1 for MinAtar's 0/1 grids); anything else is
refused before the buffer changes. ``get`` returns ``u.div(s)``, the same float32 division.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import LazyTensorStorage

from torchrl_impper.replay.checks import check_positive_int
from torchrl_impper.replay.state_file import load_state

STACK_DIM = -3  # CatFrames(dim=-3): stacks are [N * c, H, W]
REFERENCE_LIMIT = 127  # references are int8: hops in [-n, H], which in [-1, 2N]
_FORMAT = 2  # checkpoint format: 2 keeps the references beside the items (1 kept them inside)
_LAYOUT_FILE = "frame_storage.json"


class Incoming(NamedTuple):
    """A write, validated (:meth:`FrameStorage._checked`)."""

    positions: torch.Tensor  # each item's write position w
    obs: torch.Tensor  # the obs stacks, [B, N, c, H, W]
    next_obs: torch.Tensor  # the next stacks, [B, N, c, H, W]
    steps: torch.Tensor  # t, each item's step in its episode
    ahead: torch.Tensor  # k, each item's steps to its next observation


class OwnFrame(NamedTuple):
    """A stack entry that no reference rebuilds, kept as its slot's own side frame."""

    item: int  # its item in the write
    entry: int  # its index among the slot's 2N stack entries (obs first, then next)
    frame: torch.Tensor  # uint8 levels


class Plan(NamedTuple):
    """What a write keeps (:meth:`FrameStorage._planned`; the module docstring's layout)."""

    newest: torch.Tensor  # g_w, each slot's newest frame of its next stack, uint8 [B, *frame]
    starts: dict[int, torch.Tensor]  # the episode starts' side frames, by write position
    references: torch.Tensor  # [B, 2, 2N]: (hops, which) per stack entry
    own: list[OwnFrame]  # the entries kept as their slot's own side frames


class FrameStorage(LazyTensorStorage):
    """A :class:`~torchrl.data.LazyTensorStorage` of the scalars plus one ``uint8`` frame a slot.

    Args:
        max_size: slots (transitions) kept.

    Keyword Args:
        key: the observation key; ``key`` and ``("next", key)`` are rebuilt on ``get``.
        frames_per_stack: ``N`` of ``CatFrames(N)`` (1: no stacking, e.g. MinAtar).
        scale: stacks hold ``u / scale`` (255 for ``ToTensorImage`` frames, 1 for 0/1 grids).
        num_envs: ``E``, environments written time-major (``collector.num_envs``).
        n_steps: ``n`` of the buffer's ``MultiStepTransform`` (1: none).
        step_count_key: each item's step in its episode (TorchRL's ``StepCounter``).
        steps_to_next_obs_key: written by ``MultiStepTransform``; 1 when absent.
        **kwargs: passed to :class:`~torchrl.data.LazyTensorStorage` (``device`` must stay CPU).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import TensorDictReplayBuffer
        >>> frames = torch.randint(0, 256, (7, 1, 2, 2), dtype=torch.uint8)  # f_0 .. f_6
        >>> stack = lambda ts: torch.cat([frames[max(t, 0)] for t in ts]).div(255)
        >>> steps = TensorDict(
        ...     pixels=torch.stack([stack(range(t - 3, t + 1)) for t in range(6)]),
        ...     next=TensorDict(pixels=torch.stack([stack(range(t - 2, t + 2)) for t in range(6)])),
        ...     step_count=torch.arange(6),
        ...     batch_size=[6],
        ... )
        >>> rb = TensorDictReplayBuffer(storage=FrameStorage(4), batch_size=2)
        >>> _ = rb.extend(steps[:3]), rb.extend(steps[3:])  # 6 steps into 4 slots: 0 and 1 overwritten
        >>> torch.equal(rb.storage.get(torch.arange(4))["pixels"], steps["pixels"][[4, 5, 2, 3]])
        True
        >>> rb.storage.frame_bytes()  # 4-byte frames: 4 slots, f_0 (side), 2 overwritten yet referenced
        28
    """

    def __init__(
        self,
        max_size: int,
        *,
        key: str = "pixels",
        frames_per_stack: int = 4,
        scale: float = 255.0,
        num_envs: int = 1,
        n_steps: int = 1,
        step_count_key: str = "step_count",
        steps_to_next_obs_key: str = "steps_to_next_obs",
        **kwargs: Any,
    ) -> None:
        for name, value in (
            ("max_size", max_size),
            ("frames_per_stack", frames_per_stack),
            ("num_envs", num_envs),
            ("n_steps", n_steps),
        ):
            check_positive_int(name, value)
        if not scale > 0:
            raise ValueError(f"FrameStorage: scale={scale!r} must be > 0 (255 for image frames)")
        horizon = int(n_steps) + int(frames_per_stack) - 1  # H: the furthest reference, in steps
        if max(horizon, 2 * int(frames_per_stack) + 1) > REFERENCE_LIMIT:
            raise ValueError(
                f"FrameStorage: n_steps={n_steps} with frames_per_stack={frames_per_stack} needs "
                f"references {horizon} steps back and up to {2 * frames_per_stack + 1} side frames a "
                f"slot; the int8 references hold at most {REFERENCE_LIMIT} of each."
            )
        super().__init__(max_size, **kwargs)
        if self.device.type != "cpu":
            raise ValueError(f"FrameStorage: device={self.device} must be cpu (the frames stay on the CPU)")
        self.key, self.frames_per_stack, self.scale = key, int(frames_per_stack), float(scale)
        self.num_envs, self.n_steps = int(num_envs), int(n_steps)
        self.step_count_key, self.steps_to_next_obs_key = step_count_key, steps_to_next_obs_key
        self.horizon = horizon
        self._frame_table: torch.Tensor | None = None  # [max_size, *frame] uint8: g per slot
        self._references: torch.Tensor | None = None  # [max_size, 2, 2N] int8: (hops, which)
        self._reset_frames()

    def _reset_frames(self) -> None:
        self._stack_dtype = torch.get_default_dtype()
        self._side: dict[int, torch.Tensor] = {}  # write position -> [m, *frame] side frames
        self._kept: dict[int, torch.Tensor] = {}  # overwritten position -> its g, still referenced
        self._written = 0  # writes so far (the next write's position)
        self._held: dict | None = None  # key -> (dtype, item shape) of the stored scalars

    def _allocate(self, frame_shape: torch.Size) -> None:
        if self._frame_table is None:
            self._frame_table = torch.empty((self.max_size, *frame_shape), dtype=torch.uint8)
            self._references = torch.empty((self.max_size, 2, 2 * self.frames_per_stack), dtype=torch.int8)

    # ----------------------------------------------------------------------------- write
    def set(self, cursor: Any, data: Any, *, set_cursor: bool = True) -> None:
        if not set_cursor:
            raise NotImplementedError(
                "FrameStorage writes in round-robin order only (rb.extend / rb.add); item "
                "assignment (storage[index] = ...) would break the frame references."
            )
        if is_tensor_collection(data) and data.batch_dims == 0:  # rb.add: one transition
            data, cursor = data.unsqueeze(0), torch.as_tensor(cursor).reshape(1)
        write = self._checked(cursor, data)
        plan = self._planned(write)
        scalars = self._checked_scalars(data.exclude(self.key, ("next", self.key)))
        # nothing has changed so far: a refused write left the buffer as it was
        positions = write.positions
        count, slots, first = len(positions), positions % self.max_size, self._written % self.max_size
        self._keep_overwritten(count)
        self._allocate(plan.newest.shape[1:])
        if not self._written:
            self._stack_dtype = write.obs.dtype
        self._written += count
        self._side.update(plan.starts)
        for own in plan.own:  # a broken link: keep the frame itself
            side = self._own_side_frame(int(positions[own.item]), own.frame)
            plan.references[own.item, :, own.entry] = torch.tensor([0, side])
        # through a slice where the write does not wrap: a row copy, cheaper than an index
        rows = slice(first, first + count) if first + count <= self.max_size else slots
        cast(torch.Tensor, self._frame_table)[rows] = plan.newest  # both allocated above
        cast(torch.Tensor, self._references)[rows] = plan.references.to(torch.int8)
        super().set(rows, scalars)

    def _checked(self, cursor: Any, data: Any) -> Incoming:
        """The write's positions, stacks (``[B, N, c, H, W]`` views), steps and ``k``, validated."""
        if not is_tensor_collection(data) or data.batch_dims != 1:
            raise ValueError(
                "FrameStorage stores a 1-D TensorDict of transitions (or one transition), got "
                f"{type(data).__name__} of batch size {getattr(data, 'batch_size', None)}: use "
                "rb.extend(td) or rb.add(td) with a TensorDictReplayBuffer (its writer flattens "
                "[envs, T])."
            )
        count = data.shape[0]
        if count > self.max_size:
            raise ValueError(
                f"FrameStorage: one write of {count} items exceeds max_size={self.max_size}: "
                "extend in smaller batches."
            )
        positions = self._written + torch.arange(count)
        slots = torch.as_tensor(cursor).reshape(-1).long()
        if slots.numel() != count or not torch.equal(slots, positions % self.max_size):
            raise ValueError(
                f"FrameStorage: the writer wrote to slots {slots[:4].tolist()}..., not the round-robin "
                f"slots {(positions % self.max_size)[:4].tolist()}...: use a TimestampWriter (it "
                "puts its cursor back when a write is refused; TorchRL's RoundRobinWriter does not) "
                "and no consuming sampler."
            )
        for name in (self.key, ("next", self.key), self.step_count_key):
            if data.get(name, None) is None:
                hint = "add TorchRL's StepCounter to the env" if name == self.step_count_key else ""
                raise KeyError(f"FrameStorage(key={self.key!r}) needs {name!r} in every item. {hint}")
        obs, nxt = self._stack(data, self.key), self._stack(data, ("next", self.key))
        steps = data[self.step_count_key].reshape(count, -1)[:, 0].long()
        ahead = data.get(self.steps_to_next_obs_key, None)
        ahead = torch.ones_like(steps) if ahead is None else ahead.reshape(count, -1)[:, 0].long()
        if (steps < 0).any() or (ahead < 1).any() or (ahead > self.n_steps).any():
            raise ValueError(
                f"FrameStorage: {self.step_count_key!r} must be >= 0 and {self.steps_to_next_obs_key!r} "
                f"in [1, n_steps={self.n_steps}]; got step counts {steps[:4].tolist()}... and "
                f"{ahead[:4].tolist()}...: set n_steps to the MultiStepTransform's n."
            )
        return Incoming(positions, obs, nxt, steps, ahead)

    def _checked_scalars(self, scalars: TensorDictBase) -> TensorDictBase:
        """``scalars``, refused unless each entry the memory already holds comes with its stored
        dtype and item shape (TorchRL's storage would refuse it halfway through the write). The
        stored ``(dtype, item shape)`` per key are kept, and read again after a write adds keys."""
        if not self.initialized:
            return scalars
        if self._held is None:
            self._held = {
                name: (value.dtype, value.shape[1:]) if isinstance(value, torch.Tensor) else None
                for name, value in self._storage.items(include_nested=True, leaves_only=True)
            }
        held, new = self._held, False
        for name, value in scalars.items(include_nested=True, leaves_only=True):
            kind = held.get(name, False)
            if kind is False:
                new = True
            elif kind is not None and isinstance(value, torch.Tensor):
                if value.dtype != kind[0] or value.shape[1:] != kind[1]:
                    raise ValueError(
                        f"FrameStorage: {name!r} comes as {value.dtype} of item shape "
                        f"{tuple(value.shape[1:])}, the memory holds {kind[0]} of item shape "
                        f"{tuple(kind[1])}: write every batch with the keys, dtypes and shapes "
                        "of the first."
                    )
        if new:
            self._held = None  # read again at the next write, with the keys this one adds
        return scalars

    def _stack(self, data: TensorDictBase, name: Any) -> torch.Tensor:
        """``data[name]`` (``[B, N * c, H, W]``) viewed as ``[B, N, c, H, W]``."""
        stack, n = data[name], self.frames_per_stack
        if stack.dim() < 4 or stack.shape[STACK_DIM] % n:
            raise ValueError(
                f"FrameStorage: {name!r} of shape {tuple(stack.shape)} is not a stack of "
                f"frames_per_stack={n} frames along dim {STACK_DIM} ([B, N * c, H, W])."
            )
        if not stack.is_floating_point():
            raise self._not_levels(name, stack)
        return stack.unflatten(STACK_DIM, (n, -1))

    def _planned(self, write: Incoming) -> Plan:
        """What the write keeps (:class:`Plan`), checked against the incoming stacks before
        anything changes."""
        positions, obs, nxt, steps, ahead = write
        n = self.n_steps
        offsets = torch.arange(self.frames_per_stack) - (self.frames_per_stack - 1)
        frame_index = torch.cat([steps[:, None] + offsets, (steps + ahead)[:, None] + offsets], 1).clamp(
            min=0
        )
        from_g = frame_index >= n
        hops = torch.where(from_g, steps[:, None] + n - frame_index, steps[:, None] - frame_index)
        which = torch.where(from_g, -1, 0)
        # the frames kept, rounded unchecked: each is a stack entry (g the newest of next, a
        # start's side frame the newest of obs), and every entry below either equals a rebuilt
        # level u / s or goes through _levels, so a frame that is not a level is refused
        g = self._rounded(nxt[:, -1])
        first = torch.nonzero(steps < n).reshape(-1)  # an episode's first n frames
        start_frames = self._rounded(obs[first, -1:]).unbind(0)
        starts = dict(zip(positions[first].tolist(), start_frames, strict=True))
        fetched, found = self._fetch(
            *self._halves(positions[:, None] - hops * self.num_envs, which), g, starts
        )
        rebuilt = self._floats(fetched, obs.dtype)  # what get returns, compared with the input
        own, per_stack = [], self.frames_per_stack
        if not (bool(found.all()) and torch.equal(rebuilt[0], obs) and torch.equal(rebuilt[1], nxt)):
            same = torch.stack(
                [(rebuilt[0] == obs).flatten(2).all(-1), (rebuilt[1] == nxt).flatten(2).all(-1)]
            )
            for half, item, within in torch.nonzero(~(found & same)).tolist():  # within its stack
                name, stack = (self.key, obs) if half == 0 else (("next", self.key), nxt)
                frame = self._levels(stack[item, within], name)
                own.append(OwnFrame(item, half * per_stack + within, frame))
        return Plan(g, starts, torch.stack([hops, which], 1), own)

    def _levels(self, frames: torch.Tensor, name: Any) -> torch.Tensor:
        """``frames`` (values ``u / scale``) as ``uint8`` ``u``, refused unless :meth:`get`
        rebuilds them exactly (so values outside ``[0, 255 / scale]`` are refused too)."""
        units = self._rounded(frames)
        rebuilt = self._floats(units, frames.dtype)
        if not torch.equal(rebuilt, frames):
            raise self._not_levels(name, frames, frames[rebuilt != frames].reshape(-1)[0])
        return units

    def _rounded(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.mul(self.scale).round_().clamp_(0, 255).to(torch.uint8)

    def _floats(self, units: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """``u / scale`` in float32 (``ToTensorImage``'s division), then as ``dtype``."""
        return units.to(torch.float32, memory_format=torch.contiguous_format).div_(self.scale).to(dtype)

    def _not_levels(self, name: Any, stack: torch.Tensor, value: torch.Tensor | None = None) -> ValueError:
        example = "" if value is None else f" (such as {float(value)!r})"
        return ValueError(
            f"FrameStorage: {name!r} ({stack.dtype}) holds values{example} that are not u / {self.scale:g} "
            "for integers u in [0, 255], so one uint8 frame cannot hold them: quantize the "
            "frames in the env (torchrl_impper.envs.QuantizeFrames after Resize) or keep the "
            "float storage (replay.memory=float)."
        )

    def _keep_overwritten(self, count: int) -> None:
        """Before ``count`` writes: set aside ``g`` of the positions they overwrite that newer
        slots may still reference; forget what nothing can reference any more."""
        written, capacity = self._written, self.max_size
        oldest_needed = written + count - capacity - self.horizon * self.num_envs
        for position in range(max(0, written - capacity, oldest_needed), max(0, written + count - capacity)):
            self._kept[position] = cast(torch.Tensor, self._frame_table)[position % capacity].clone()
        for store in (self._kept, self._side):  # both are filled in position order
            while store and next(iter(store)) < oldest_needed:
                del store[next(iter(store))]

    def _own_side_frame(self, position: int, frame: torch.Tensor) -> int:
        """The index of ``frame`` among the side frames of ``position``, added if new."""
        side = self._side.get(position)
        if side is not None:
            same = torch.nonzero((side == frame).flatten(1).all(-1)).reshape(-1)
            if len(same):
                return int(same[0])
            self._side[position] = torch.cat([side, frame[None]])
            return len(side)
        self._side[position] = frame[None].clone()
        return 0

    def _halves(self, positions: torch.Tensor, which: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """References ``[B, 2N]`` as ``[2, B, N]`` (obs, next): each stack then comes out of
        :meth:`_fetch` as one contiguous block."""
        n = self.frames_per_stack
        halves = tuple(x.view(len(x), 2, n).transpose(0, 1) for x in (positions, which))
        return cast("tuple[torch.Tensor, torch.Tensor]", halves)

    def _fetch(
        self,
        positions: torch.Tensor,
        which: torch.Tensor,
        new_g: torch.Tensor | None = None,
        new_side: dict[int, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The frames ``(positions, which)`` reference, and whether each one exists. Positions
        from ``self._written`` on belong to a write under way: ``new_g`` holds their ``g``,
        ``new_side`` their side frames."""
        written, table, capacity = self._written, self._frame_table, self.max_size
        frame = cast(torch.Tensor, table).shape[1:] if new_g is None else new_g.shape[1:]
        shape, flat = (*positions.shape, *frame), positions.reshape(-1)
        # index_select: a 1-D gather, several times faster than table[positions]
        out = (
            torch.zeros(shape, dtype=torch.uint8)
            if table is None
            else table.index_select(0, flat % capacity).view(shape)
        )
        found = (positions >= 0) & (positions < written + (0 if new_g is None else len(new_g)))
        resolved = (which < 0) & (positions >= written - capacity) & (positions < written)
        if new_g is not None:
            fresh = found & (which < 0) & (positions >= written)
            if bool(fresh.any()):  # one gather from the table's rows and the write's g
                rows = torch.where(fresh.reshape(-1), len(flat) + flat - written, torch.arange(len(flat)))
                out = torch.cat([out.view(-1, *frame), new_g]).index_select(0, rows).view(shape)
            resolved |= fresh
        for entry in torch.nonzero(found & ~resolved).tolist():  # side, set-aside frames: rare
            entry = tuple(entry)
            position, m = int(positions[entry]), int(which[entry])
            if m < 0:
                frames = self._kept.get(position)
            else:
                frames = (self._side if position < written else new_side or {}).get(position)
            if frames is None or (m >= 0 and m >= len(frames)):
                found[entry] = False
            else:
                out[entry] = frames if m < 0 else frames[m]
        return out, found

    # ----------------------------------------------------------------------------- read
    def get(self, index: Any) -> TensorDictBase:
        """The items at ``index`` with ``key`` and ``("next", key)`` rebuilt as float stacks."""
        data = super().get(index)
        single = data.batch_dims == 0
        if single:
            data = data.unsqueeze(0)
        slots = self._slots(index, len(data))
        last, capacity = self._written - 1, self.max_size  # slot s holds the last write w = s (mod C)
        positions = slots if last < capacity else last - (last - slots) % capacity
        references = cast(torch.Tensor, self._references).index_select(0, slots).long()
        frames, found = self._fetch(
            *self._halves(positions[:, None] - references[:, 0] * self.num_envs, references[:, 1])
        )
        if not bool(found.all()):
            raise RuntimeError("FrameStorage: a frame reference no longer resolves (a bug: please report it)")
        stacks = self._floats(frames, self._stack_dtype)  # [2, B, N, c, H, W] -> [B, N * c, H, W]
        data.set(self.key, stacks[0].flatten(1, 2))
        data.set(("next", self.key), stacks[1].flatten(1, 2))
        return data[0] if single else data

    def _slots(self, index: Any, count: int) -> torch.Tensor:
        """``index`` (an int, a slice, a tensor, an array or a list) as ``count`` slot numbers."""
        if isinstance(index, slice):
            slots = torch.arange(*index.indices(len(self)))
        else:
            slots = torch.as_tensor(index).reshape(-1)
        if slots.dtype == torch.bool or slots.is_floating_point() or slots.numel() != count:
            raise TypeError(
                f"FrameStorage.get: index of type {type(index).__name__} is not supported: use "
                "integers (a tensor, an array, a list or an int) or a slice."
            )
        return slots.long() % len(self)  # a negative index counts from the end, as for the items

    # ----------------------------------------------------------------------------- size
    def frame_bytes(self) -> int:
        """Bytes of frames held: the per-slot table (filled part) plus side and set-aside frames."""
        if self._frame_table is None:
            return 0
        per_frame = self._frame_table[0].numel()
        extra = sum(len(v) for v in self._side.values()) + len(self._kept)
        return per_frame * (len(self) + extra)

    def reference_bytes(self) -> int:
        """Bytes of the filled slots' references (``2 x 2N`` int8 a slot)."""
        return 0 if self._references is None else len(self) * self._references[0].numel()

    # ----------------------------------------------------------------------------- state
    def _layout(self) -> dict[str, Any]:
        return {
            "max_size": self.max_size,
            "key": self.key,
            "frames_per_stack": self.frames_per_stack,
            "scale": self.scale,
            "num_envs": self.num_envs,
            "n_steps": self.n_steps,
        }

    def _check_layout(self, saved: dict[str, Any]) -> None:
        saved = dict(saved)
        version = saved.pop("format", 1)
        if version != _FORMAT:
            raise ValueError(
                f"FrameStorage: the saved memory is in format {version}, this version reads format "
                f"{_FORMAT} (references beside the items): resume with the version that saved it."
            )
        mine = self._layout()
        different = {
            name: (saved.get(name), value) for name, value in mine.items() if saved.get(name) != value
        }
        if different:
            raise ValueError(
                f"FrameStorage: the saved memory was built with other settings (saved, here): {different}; "
                "build the buffer with the checkpoint's settings."
            )

    def _aside(self) -> dict[str, Any]:
        return {
            "written": self._written,
            "dtype": str(self._stack_dtype).removeprefix("torch."),
            "side": self._side,
            "kept": self._kept,
        }

    def _restore(self, layout: dict, aside: dict, parts: dict[str, Any] | None) -> None:
        """Loads a saved state into this (identically built) storage; ``parts``: the filled
        slots' ``items`` (scalars), ``frames`` and ``references`` (arrays, tensors or memmaps)."""
        self._check_layout(layout)
        self._empty()
        count = 0 if parts is None else parts["items"].shape[0]
        if count:
            parts = cast("dict[str, Any]", parts)  # count > 0: parts is set
            if not self.initialized:
                self._init(parts["items"][0])
            self._storage[:count] = parts["items"]
            frames = parts["frames"]
            self._allocate(frames.shape[1:])
            table, references = cast(torch.Tensor, self._frame_table), cast(torch.Tensor, self._references)
            for start in range(0, count, 65_536):  # copied in chunks: a mmap'd file is never read whole
                stop = min(count, start + 65_536)
                table[start:stop] = torch.as_tensor(np.array(frames[start:stop]))
            references[:count] = torch.as_tensor(np.array(parts["references"]))
        self._len = count
        self._written = int(aside["written"])
        self._stack_dtype = getattr(torch, aside["dtype"])
        self._side, self._kept = dict(aside["side"]), dict(aside["kept"])

    def state_dict(self) -> dict[str, Any]:
        count = len(self)
        parts = None
        if count:
            parts = {
                "items": self._storage[:count].clone(),
                "frames": cast(torch.Tensor, self._frame_table)[:count].clone(),  # count > 0: allocated
                "references": cast(torch.Tensor, self._references)[:count].clone(),
            }
        return {"layout": {**self._layout(), "format": _FORMAT}, "aside": self._aside(), "parts": parts}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._restore(state_dict["layout"], state_dict["aside"], state_dict.get("parts"))

    def dumps(self, path: str | Path) -> None:
        """Writes the filled part only: ``items`` (scalars, memory-mapped), ``frames.npy`` and
        ``references.npy`` (written straight from the tables, no second copy in RAM), the side
        and set-aside frames, and the layout."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        count = len(self)
        if count:
            self._storage[:count].memmap(path / "items")
            np.save(path / "frames.npy", cast(torch.Tensor, self._frame_table)[:count].numpy())  # allocated
            np.save(path / "references.npy", cast(torch.Tensor, self._references)[:count].numpy())
        torch.save(self._aside(), path / "aside.pt")
        layout = {**self._layout(), "format": _FORMAT, "len": count}
        (path / _LAYOUT_FILE).write_text(json.dumps(layout))

    def loads(self, path: str | Path) -> None:
        path = Path(path)
        layout = json.loads((path / _LAYOUT_FILE).read_text())
        count = layout.pop("len")
        parts = None
        if count:
            parts = {
                "items": TensorDict.load_memmap(path / "items", allow_pickle=False),
                "frames": np.load(path / "frames.npy", mmap_mode="r", allow_pickle=False),
                "references": np.load(path / "references.npy", mmap_mode="r", allow_pickle=False),
            }
        self._restore(layout, load_state(path / "aside.pt"), parts)
        self._bump_mutation_revision()

    def _empty(self) -> None:
        super()._empty()
        self._reset_frames()
