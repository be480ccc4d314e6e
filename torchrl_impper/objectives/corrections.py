"""The replay corrections :class:`~torchrl_impper.ImpPERLoss` applies, one :class:`Correction`
each in :data:`CORRECTIONS`: the batch keys it reads, its sample weights :math:`u` and the
diagnostics of their parts.

=============  ======================================  ==========================================
name           :math:`u_j`                             reads (``ImpPERLoss.tensor_keys``)
=============  ======================================  ==========================================
``impper``     :math:`w_j v_j` (eq. 12)                ``stored_probability``, ``impper_state``
``impper_sn``  :math:`w_j v_j / \\overline{w v}`        ``stored_probability``, ``impper_state``
``impper_rank``  :math:`w_j v_j`, fresh ranks estimated    ``stored_probability``, ``impper_state``,
               from a sweep (rank-based Imp-PER)       ``rank_sketch``
``per``        :math:`(p_j / p_{\\min})^{-\\beta}`        ``priority_weight``
``none``       1                                       nothing
=============  ======================================  ==========================================

A weight function is called as ``weights(keys, batch, abs_td, tau_min, tau_max, parts)`` with
the loss's keys, the batch, the fresh :math:`|\\tilde\\delta|` (``[B]``, detached), the
truncation of :math:`w` (``tau_max=None``: :math:`\\sqrt{B}`) and whether to return the parts
(``w``, ``v`` and the clipped mask, for the diagnostics); it returns ``(u, parts or None)``.
No ``no_grad`` context is needed: ``abs_td`` is detached and the sampler's entries carry no
graph, so ``u`` is a constant for autograd as it is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from torchrl_impper.objectives.weights import (
    rank_weight_terms,
    self_normalised_terms,
    truncation,
    weight_terms,
)
from torchrl_impper.replay.rank_impper import sketch_ranks
from torchrl_impper.replay.sampler import impper_state

Parts = dict[str, torch.Tensor]
WeightFn = Callable[
    [object, TensorDictBase, torch.Tensor, float, "float | None", bool], tuple[torch.Tensor, "Parts | None"]
]


@dataclass(frozen=True)
class Correction:
    """One replay correction.

    Attributes:
        reads: the fields of ``ImpPERLoss._AcceptedKeys`` it reads from the batch (the loss's
            ``in_keys`` end with them).
        weights: the weight function (module docstring).
        diagnostics: the output keys of its parts, after ``weight_mean``, ``weight_max``, ``ess``.
    """

    reads: tuple[str, ...]
    weights: WeightFn
    diagnostics: tuple[str, ...] = ()


IMPPER_DIAGNOSTICS = ("w_mean", "w_max", "v_mean", "v_max", "clip_fraction")


def _uniform(keys, batch, abs_td, tau_min, tau_max, parts):
    return torch.ones_like(abs_td), None


def _per(keys, batch, abs_td, tau_min, tau_max, parts):
    weight = batch.get(keys.priority_weight, None)
    if weight is None:
        raise KeyError(
            f"ImpPERLoss(correction='per') needs {keys.priority_weight!r} in the batch: "
            "sample with torchrl.data.PrioritizedSampler (or torchrl_impper.LaBERSampler)."
        )
    return weight.reshape(-1).to(abs_td.dtype), None


def _stored_probability(keys, batch: TensorDictBase, correction: str) -> torch.Tensor:
    stored = batch.get(keys.stored_probability, None)
    if stored is None:
        raise KeyError(
            f"ImpPERLoss(correction={correction!r}) needs {keys.stored_probability!r} in the "
            "batch: sample with torchrl_impper.ImpPERSampler (and its TimestampWriter)."
        )
    return stored if stored.ndim == 1 else stored.reshape(-1)


def _parts(ratio, w, v, tau_min: float, tau_max: float) -> Parts:
    return {"w": w, "v": v, "clipped": (ratio < tau_min) | (ratio > tau_max)}


def _impper(keys, batch, abs_td, tau_min, tau_max, parts):
    stored = _stored_probability(keys, batch, "impper")
    tau_max = truncation(abs_td, tau_max)
    _, ratio, w, v = weight_terms(
        abs_td, stored, **impper_state(batch, keys.impper_state), tau_min=tau_min, tau_max=tau_max
    )
    return (w * v).to(abs_td.dtype), _parts(ratio, w, v, tau_min, tau_max) if parts else None


def _self_normalised(keys, batch, abs_td, tau_min, tau_max, parts):
    """Reads neither :math:`\\tilde Z` nor :math:`\\min_q` (they cancel)."""
    stored = _stored_probability(keys, batch, "impper_sn")
    state = impper_state(batch, keys.impper_state)
    tau_max = truncation(abs_td, tau_max)
    ratio, w, v, weight = self_normalised_terms(
        abs_td, stored, state["alpha"], state["eps"], state["beta"], tau_min, tau_max
    )
    return weight.to(abs_td.dtype), _parts(ratio, w, v, tau_min, tau_max) if parts else None


def _impper_rank(keys, batch, abs_td, tau_min, tau_max, parts):
    """:math:`q_j` from the fresh rank the batch's sketch estimates for :math:`|\\tilde\\delta_j|`."""
    stored = _stored_probability(keys, batch, "impper_rank")
    sketch = batch.get(keys.rank_sketch, None)
    if sketch is None:
        raise KeyError(
            f"ImpPERLoss(correction='impper_rank') needs {keys.rank_sketch!r} in the batch: sample "
            "with torchrl_impper.RankImpPERSampler."
        )
    state = impper_state(batch, keys.impper_state)
    tau_max = truncation(abs_td, tau_max)
    rank = sketch_ranks(abs_td, sketch.reshape(-1, *sketch.shape[-2:])[0])  # one sketch per draw
    _, ratio, w, v = rank_weight_terms(
        rank, stored, state["predicted_sum"], state["min_q"], state["alpha"], state["beta"], tau_min, tau_max
    )
    return (w * v).to(abs_td.dtype), _parts(ratio, w, v, tau_min, tau_max) if parts else None


CORRECTIONS: dict[str, Correction] = {
    "impper": Correction(("stored_probability", "impper_state"), _impper, IMPPER_DIAGNOSTICS),
    "impper_sn": Correction(("stored_probability", "impper_state"), _self_normalised, IMPPER_DIAGNOSTICS),
    "impper_rank": Correction(
        ("stored_probability", "impper_state", "rank_sketch"), _impper_rank, IMPPER_DIAGNOSTICS
    ),
    "per": Correction(("priority_weight",), _per),
    "none": Correction((), _uniform),
}
