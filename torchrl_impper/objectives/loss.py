"""The loss wrapper: per-sample TorchRL loss, reduced with the replay correction.

``ImpPERLoss`` wraps a TorchRL :class:`~torchrl.objectives.DQNLoss` or
:class:`~torchrl.objectives.DDPGLoss`, runs it per sample (``reduction="none"``, TorchRL's own
PER weighting switched off) and reduces each weighted loss key as

.. math::  L = \\frac{1}{B} \\sum_j u_j\\, l_j, \\qquad
    u_j = \\begin{cases}
        w_j v_j & \\text{correction="impper" (eq. 12)} \\\\
        (p_j / p_{\\min})^{-\\beta} & \\text{correction="per" (TorchRL's PER weight)} \\\\
        1 & \\text{correction="none" (uniform replay)}
    \\end{cases}

with :math:`u` constant for autograd. It writes the fresh :math:`|\\tilde\\delta_j|` (not TorchRL's
squared error) under the priority key, so ``rb.update_tensordict_priority(batch)`` stores the same
quantity the sampler's :math:`p` and the loss's :math:`q` are defined on.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import DDPGLoss, LossModule

from torchrl_impper.objectives.weights import ImpPERWeights, effective_sample_size, impper_weights
from torchrl_impper.replay.sampler import impper_state

CORRECTIONS = ("impper", "per", "none")


class ImpPERLoss(LossModule):
    """Applies the Imp-PER (or PER, or no) correction to a per-sample TorchRL loss.

    Args:
        loss_module: a :class:`~torchrl.objectives.DQNLoss` (use ``double_dqn=True`` for the
            paper's DDQN) or :class:`~torchrl.objectives.DDPGLoss`. Its ``reduction`` is set to
            ``"none"`` and its ``use_prioritized_weights`` to ``False``: this wrapper reduces.
            Give target-network updaters the inner loss: ``HardUpdate(loss.loss_module, ...)``.

    Keyword Args:
        correction: ``"impper"`` (default), ``"per"`` or ``"none"``.
        tau_min: lower truncation of :math:`w` (paper: 0).
        tau_max: upper truncation of :math:`w`; ``None`` means :math:`\\sqrt{B}` (paper).
        weight_actor: DDPG only: also weight ``loss_actor`` (TorchRL's PER weights both; the
            paper's correction targets the critic's TD loss, so the default is ``False``).

    The output holds the reduced loss keys (``"loss"`` for DQN; ``"loss_value"`` and
    ``"loss_actor"`` for DDPG), the batch means of the inner loss's other outputs, and
    diagnostics: ``weight_mean``, ``weight_max``, ``ess`` (Kish's effective sample size of
    :math:`u`) and, for Imp-PER, ``w_mean``, ``w_max``, ``v_mean``, ``v_max``,
    ``clip_fraction``. Set ``loss.report_diagnostics = False`` to skip them on steps nobody logs
    (about ten small reductions; the trainers compute them only on the step before a log).
    """

    @dataclass
    class _AcceptedKeys:
        """Batch keys read by the wrapper (the priority key is the inner loss's)."""

        priority_weight: NestedKey = "priority_weight"
        stored_probability: NestedKey = "stored_probability"
        impper_state: NestedKey = "impper_state"  # columns: IMPPER_STATE_FIELDS

    default_keys = _AcceptedKeys

    def __init__(
        self,
        loss_module: LossModule,
        *,
        correction: str = "impper",
        tau_min: float = 0.0,
        tau_max: float | None = None,
        weight_actor: bool = False,
    ) -> None:
        if correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {CORRECTIONS}, got correction={correction!r}.")
        if tau_min < 0:
            raise ValueError(f"tau_min must be >= 0, got tau_min={tau_min}.")
        if tau_max is not None and tau_max < tau_min:
            raise ValueError(
                f"tau_max must be >= tau_min, got tau_max={tau_max} < tau_min={tau_min}; "
                "use tau_max=None for sqrt(batch size)."
            )
        super().__init__()
        loss_module.reduction = "none"
        loss_module.use_prioritized_weights = False
        self.loss_module = loss_module
        self.correction = correction
        self.report_diagnostics = True
        self.tau_min = float(tau_min)
        self.tau_max = tau_max
        self.is_ddpg = isinstance(loss_module, DDPGLoss)
        if self.is_ddpg:
            self.weighted_keys = ("loss_value", "loss_actor") if weight_actor else ("loss_value",)
        else:
            self.weighted_keys = ("loss",)

    @property
    def priority_key(self) -> NestedKey:
        return self.loss_module.tensor_keys.priority

    def make_value_estimator(self, *args, **kwargs):
        """Forwards to the inner loss (``gamma`` and the estimator live there)."""
        return self.loss_module.make_value_estimator(*args, **kwargs)

    def _abs_td_error(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Turns the inner loss's squared TD error into ``|d|``, in place, and returns it flat."""
        squared = tensordict.get(self.priority_key)
        abs_td = squared.clamp_min(0).sqrt()
        tensordict.set(self.priority_key, abs_td)
        return abs_td.reshape(-1)

    @torch.no_grad()
    def td_error(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Fresh ``|td_error|`` of a batch without gradient (for sweeps); shape ``[B]``.

        DDPG runs only the critic's loss (the priority is the critic's TD error).
        """
        if self.is_ddpg:
            self.loss_module.loss_value(tensordict)
        else:
            self.loss_module(tensordict)
        return self._abs_td_error(tensordict)

    @torch.no_grad()
    def _sample_weights(
        self, tensordict: TensorDictBase, abs_td: torch.Tensor
    ) -> tuple[torch.Tensor, ImpPERWeights | None]:
        """The weights ``u`` (constants for autograd) and, for Imp-PER, their parts."""
        keys = self.tensor_keys
        if self.correction == "none":
            return torch.ones_like(abs_td), None
        if self.correction == "per":
            weight = tensordict.get(keys.priority_weight, None)
            if weight is None:
                raise KeyError(
                    f"ImpPERLoss(correction='per') needs {keys.priority_weight!r} in the batch: "
                    "sample with torchrl.data.PrioritizedSampler."
                )
            return weight.reshape(-1).to(abs_td.dtype), None
        stored = tensordict.get(keys.stored_probability, None)
        if stored is None:
            raise KeyError(
                f"ImpPERLoss(correction='impper') needs {keys.stored_probability!r} in the "
                "batch: sample with torchrl_impper.ImpPERSampler (and its TimestampWriter)."
            )
        state = impper_state(tensordict, keys.impper_state)
        out = impper_weights(
            abs_td,
            stored.reshape(-1),
            state["predicted_sum"],
            state["min_q"],
            alpha=state["alpha"],
            eps=state["eps"],
            beta=state["beta"],
            tau_min=self.tau_min,
            tau_max=self.tau_max,
        )
        return (out.importance * out.per).to(abs_td.dtype), out

    @staticmethod
    @torch.no_grad()
    def _diagnostics(weight: torch.Tensor, parts: ImpPERWeights | None) -> dict[str, torch.Tensor]:
        stats = {
            "weight_mean": weight.mean(),
            "weight_max": weight.max(),
            "ess": effective_sample_size(weight),
        }
        if parts is not None:
            stats.update(
                w_mean=parts.importance.mean(),
                w_max=parts.importance.max(),
                v_mean=parts.per.mean(),
                v_max=parts.per.max(),
                clip_fraction=parts.clipped.float().mean(),
            )
        return stats

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        per_sample = self.loss_module(tensordict)
        abs_td = self._abs_td_error(tensordict)
        weight, parts = self._sample_weights(tensordict, abs_td)
        out = {}
        for key, value in per_sample.items():
            if key in self.weighted_keys:
                out[key] = (weight * value.reshape(-1)).mean()
            elif value.is_floating_point() and value.ndim:
                out[key] = value.mean() if key.startswith("loss") else value.detach().mean()
            else:
                out[key] = value
        if self.report_diagnostics:
            out.update(self._diagnostics(weight, parts))
        return TensorDict(out, batch_size=[])
