"""``QuantizeFrames``: rounds ``[0, 1]`` float frames to the 256 levels one ``uint8`` holds.

``ToTensorImage`` divides ``uint8`` pixels by 255, but ``GrayScale`` and ``Resize`` then compute in
float, so their frames take values between the levels :math:`u / 255`. Storing such a frame as one
``uint8`` (what :class:`~torchrl_impper.replay.FrameStorage` does) must round it; this transform
rounds it in the env instead, :math:`x \\mapsto \\mathrm{round}(255 x) / 255` (clamped to
``[0, 1]``), so the policy, the float memory and the uint8 memory all see the same frames (the
standard DQN preprocessing stores uint8 frames too; the change is at most :math:`1/510` a pixel).
"""

from __future__ import annotations

import torch
from torchrl.envs import ObservationTransform

LEVELS = 255


class QuantizeFrames(ObservationTransform):
    """Rounds float frames in ``[0, 1]`` to multiples of ``1 / 255``, in place of the key.

    Examples:
        >>> import torch
        >>> QuantizeFrames()._apply_transform(torch.tensor([0.0, 0.5001, 1.2])).mul(255).tolist()
        [0.0, 128.0, 255.0]
    """

    def __init__(self, in_keys: list | None = None, out_keys: list | None = None) -> None:
        in_keys = ["pixels"] if in_keys is None else in_keys
        super().__init__(in_keys=in_keys, out_keys=list(in_keys) if out_keys is None else out_keys)

    def _apply_transform(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.mul(LEVELS).clamp_(0, LEVELS).round_().div_(LEVELS)

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)
