"""The writer that owns the replay clock and stamps every written item with it.

The clock is the number of frames written so far (``RoundRobinWriter._write_count``): the
``k``-th item ever written gets ``timestamp = k``. The writer puts that stamp into the item itself
(key ``"timestamp"``, int64) and hands it to every attached sampler that records insertions
(:meth:`ImpPERSampler.record_insertion`) before the sampler is told about the write. Because the
writer, not the training loop, stamps, a collector that writes straight into the buffer
(``Collector(replay_buffer=rb)``) is stamped as well.

A batch of several environments, laid out ``[*envs, T]`` as TorchRL's collectors give it (time
last), goes into a 1-D storage **time-major**: every environment's frame ``t`` before any frame
``t + 1``, so stamps follow time whatever the number of environments. The returned index has the
batch's own shape (``index[e, t]`` is the slot of ``data[e, t]``).

A write the storage refuses (:class:`~torchrl_impper.replay.FrameStorage` refuses frames that are
not ``uint8`` levels, for one) changes nothing here: TorchRL's writer advances its cursor and clock
before the storage sees the data, and this writer puts both back, so the next valid write lands
where it would have without the refused one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import is_tensor_collection
from torchrl.data import RoundRobinWriter, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import ConsumingSampler

from torchrl_impper._torchrl_compat import attached_entities

TIMESTAMP_KEY = "timestamp"


class TimestampWriter(RoundRobinWriter):
    """A :class:`~torchrl.data.RoundRobinWriter` that stamps each item with the frame clock.

    Args:
        timestamp_key: the key written into each item (tensordict data only).
        **kwargs: passed to :class:`~torchrl.data.RoundRobinWriter`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4), writer=TimestampWriter())
        >>> _ = rb.extend(TensorDict(obs=torch.zeros(6, 2), batch_size=[6]))
        >>> rb.writer.clock, rb.storage[:]["timestamp"].tolist()
        (6, [5, 6, 3, 4])
    """

    _cursor: int  # RoundRobinWriter's properties (untyped): declared for the type checker only
    _write_count: int

    def __init__(self, timestamp_key: str = TIMESTAMP_KEY, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.timestamp_key = timestamp_key
        self._pending_stamps = np.zeros(0, dtype=np.int64)
        self._stored = False  # whether the storage took the write under way

    @property
    def clock(self) -> int:
        """Frames written so far: the stamp of the latest write."""
        return int(self._write_count)

    def _stamp(self, data: Any, count: int, batched: bool) -> None:
        first = self.clock + 1
        self._pending_stamps = np.arange(first, first + count, dtype=np.int64)
        if is_tensor_collection(data):
            stamps = torch.from_numpy(self._pending_stamps)
            data.set(self.timestamp_key, stamps if batched else stamps[0])

    def add(self, data: Any) -> int | torch.Tensor:
        self._stamp(data, 1, batched=False)
        return self._unless_refused(super().add, data)

    def extend(self, data: Any) -> torch.Tensor:
        dims = data.batch_dims if is_tensor_collection(data) else 1
        if dims > 1 and self._storage.ndim == 1:  # [*envs, T]: write time-major
            time_major = data.permute(dims - 1, *range(dims - 1)).reshape(-1)
            index = self.extend(time_major).reshape(data.shape[-1], *data.shape[:-1])
            return index.permute(*range(1, dims), 0)
        self._stamp(data, len(data), batched=True)
        return self._unless_refused(super().extend, data)

    def _unless_refused(self, write: Any, data: Any) -> Any:
        """``write(data)``; if the storage refuses it, the cursor and the clock as they were.

        :class:`~torchrl.data.RoundRobinWriter` moves both before ``storage.set``; the entities
        are marked only after the storage took the data, so a write that fails later (an
        attached sampler refusing) is not undone here: the items are stored.
        """
        cursor, count, self._stored = self._cursor, self._write_count, False
        try:
            return write(data)
        except BaseException:
            if not self._stored:
                self._cursor, self._write_count = cursor, count
            raise

    def write_at(self, index: int | torch.Tensor, data: Any) -> int | torch.Tensor:
        raise NotImplementedError(
            "TimestampWriter writes in round-robin order only; consuming samplers that call "
            "write_at are not supported with Imp-PER."
        )

    def _mark_update_entities(self, index: torch.Tensor | int) -> None:
        self._stored = True  # the storage took the write
        stamps = self._pending_stamps
        for entity in attached_entities(self._storage):
            record = getattr(getattr(entity, "sampler", None), "record_insertion", None)
            if record is not None:
                record(index, stamps)
            entity.mark_update(index)


def extend_in_place(replay: TensorDictReplayBuffer, data: Any) -> torch.Tensor:
    """``replay.extend(data)`` as the writer's and the sampler's own calls, without TorchRL's front.

    For a ``TensorDictReplayBuffer`` (not a subclass) of one dimension (``dim_extend`` 0), a
    :class:`TimestampWriter`, a sampler that does not consume and no transform,
    ``ReplayBuffer.extend`` is ``index = writer.extend(data)`` then
    ``sampler.extend(index)`` under the buffer's locks; its front copies the batch first (the
    empty transform's ``inv`` clones it, and ``"index"`` is then set in the copy) and writes
    priorities when the batch holds the buffer's ``priority_key``. This runs the two calls alone
    (the trainers' loop, one caller, no lock needed), so the buffer ends in the state ``extend``
    leaves, bit for bit (tested), and the writer's ``"timestamp"`` entry is set in ``data`` itself.
    Any other buffer or batch goes through ``replay.extend``. A one-frame batch saves the copy and
    the front's calls every frame.
    """
    if (
        type(replay) is not TensorDictReplayBuffer  # a subclass's extend (Ray's proxy) is its own
        or not replay.initialized
        or type(replay.writer) is not TimestampWriter
        or isinstance(replay.sampler, ConsumingSampler)
        or replay.dim_extend
        or (replay.transform is not None and len(replay.transform))
        or not is_tensor_collection(data)
        or data.get(replay.priority_key, None) is not None
    ):
        return replay.extend(data)
    index = replay.writer.extend(data)
    replay.sampler.extend(index)
    return index
