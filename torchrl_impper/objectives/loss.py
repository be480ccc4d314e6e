"""The loss wrapper: per-sample TorchRL loss, reduced with the replay correction.

``ImpPERLoss`` wraps a TorchRL off-policy loss (any with an entry in the table of
:mod:`torchrl_impper.objectives.adapters`, its subclasses included), runs it per
sample (``reduction="none"``, TorchRL's own PER weighting switched off) and reduces each weighted
loss key (the critic's; the actor's with ``weight_actor=True``) as

.. math::  L = \\frac{1}{B} \\sum_j u_j\\, l_j, \\qquad
    u_j = \\begin{cases}
        w_j v_j & \\text{correction="impper" (eq. 12)} \\\\
        w_j v_j / \\overline{w v} & \\text{correction="impper_sn" (self-normalised, no sum model)} \\\\
        (p_j / p_{\\min})^{-\\beta} & \\text{correction="per" (TorchRL's PER weight; LaBER's)} \\\\
        1 & \\text{correction="none" (uniform replay)}
    \\end{cases}

with :math:`u` constant for autograd and :math:`l_j` the loss's own per-sample value (summed over
critics where the loss sums them; a ``[n_critics, B]`` loss is averaged over critics, as its
``reduction="mean"`` does), so ``correction="none"`` returns the loss's own ``reduction="mean"``.
It writes the fresh :math:`|\\tilde\\delta_j|` under the priority key (the square root where the
loss writes ``(Q - y)**2``, the value where it writes ``abs(Q - y)``), so
``rb.update_tensordict_priority(batch)`` stores the quantity the sampler's :math:`p` and the
loss's :math:`q` are defined on.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_non_tensor
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_impper._torchrl_compat import drop_updater_check, unwrapped_forward
from torchrl_impper.objectives.adapters import loss_adapter
from torchrl_impper.objectives.corrections import CORRECTIONS
from torchrl_impper.objectives.weights import effective_sample_size
from torchrl_impper.replay.checks import bind_options


class ImpPERLoss(LossModule):
    """Applies the Imp-PER (or PER, or no) correction to a per-sample TorchRL loss.

    Args:
        loss_module: a TorchRL off-policy loss with an adapter (``DQNLoss``, with
            ``double_dqn=True`` for the paper's DDQN; ``DDPGLoss``; ``SACLoss``; ... :
            :mod:`~torchrl_impper.objectives.adapters`); another raises ``TypeError``. Its
            ``reduction`` is set to ``"none"``, its ``use_prioritized_weights`` to ``False`` (this
            wrapper reduces) and, where it has one, its ``scalar_output_mode`` to
            ``"non_tensor"`` (so ``alpha`` and ``entropy`` stay in the output). Give
            target-network updaters the inner loss: ``HardUpdate(loss.loss_module, ...)``.

    Keyword Args:
        correction: ``"impper"`` (default), ``"impper_sn"``, ``"per"`` or ``"none"``
            (:data:`~torchrl_impper.objectives.corrections.CORRECTIONS`). The
            sampler must match: ``"impper"`` and ``"impper_sn"`` read what
            :class:`~torchrl_impper.ImpPERSampler` writes (``"impper_sn"`` needs no schedule: it
            reads neither :math:`\\tilde Z` nor :math:`\\min_q`, see
            :func:`~torchrl_impper.objectives.weights.self_normalised_terms`); ``"per"`` reads
            ``priority_weight`` (TorchRL's ``PrioritizedSampler``, or
            :class:`~torchrl_impper.LaBERSampler`).
        tau_min: lower truncation of :math:`w` (paper: 0).
        tau_max: upper truncation of :math:`w`; ``None`` means :math:`\\sqrt{B}` (paper).
        weight_actor: also weight the actor's loss (``loss_actor``; CQL: and ``loss_actor_bc``).
            TorchRL's PER weights every loss; the paper's correction targets the critic's TD
            loss, so the default is ``False``. Alpha (entropy) losses are never weighted.

    The output holds every inner loss key, reduced (``"loss"`` for DQN; ``"loss_value"`` and
    ``"loss_actor"`` for DDPG; ``"loss_qvalue"``, ``"loss_actor"``, ``"loss_alpha"`` for SAC), the
    batch means of the inner loss's other outputs, and
    diagnostics: ``weight_mean``, ``weight_max``, ``ess`` (Kish's effective sample size of
    :math:`u`) and, for Imp-PER and its self-normalised variant, ``w_mean``, ``w_max``,
    ``v_mean``, ``v_max``, ``clip_fraction``. Set ``loss.report_diagnostics = False`` to skip
    them on steps nobody logs (about ten small reductions; the trainers compute them only on the
    step before a log).
    """

    @dataclass
    class _AcceptedKeys:
        """Batch keys read by the wrapper (the priority key is the inner loss's)."""

        priority_weight: NestedKey = "priority_weight"
        stored_probability: NestedKey = "stored_probability"
        impper_state: NestedKey = "impper_state"  # columns: replay.sampler.IMPPER_STATE_FIELDS
        rank_sketch: NestedKey = "rank_sketch"  # replay.rank_impper: fresh errors and their ranks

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
        self.check_options(correction=correction, tau_min=tau_min, tau_max=tau_max, weight_actor=weight_actor)
        if not isinstance(loss_module, LossModule):
            raise TypeError(f"loss_module must be a torchrl LossModule, got {type(loss_module).__name__}.")
        adapter = loss_adapter(type(loss_module))
        if adapter.check is not None:
            adapter.check(loss_module)
        if not hasattr(loss_module.tensor_keys, "priority"):
            raise TypeError(
                f"{type(loss_module).__name__} declares no tensor_keys.priority: add "
                '`priority: NestedKey = "td_error"` to its _AcceptedKeys, the key it writes its TD '
                "error under."
            )
        if weight_actor and not adapter.actor_keys:
            raise ValueError(
                f"weight_actor=True, but {type(loss_module).__name__} has no actor loss to weight: "
                "drop weight_actor (its critic loss is weighted already)."
            )
        super().__init__()
        loss_module.reduction = "none"
        loss_module.use_prioritized_weights = False
        if hasattr(loss_module, "scalar_output_mode"):
            loss_module.scalar_output_mode = "non_tensor"
        self.loss_module = loss_module
        self.adapter = adapter
        self._correction_name = correction
        self._correction = CORRECTIONS[correction]
        self.report_diagnostics = True
        self.tau_min = float(tau_min)
        self.tau_max = tau_max
        self.weighted_keys = adapter.critic_keys + (adapter.actor_keys if weight_actor else ())
        self._squared = adapter.written == "squared"
        self._written_alone = self._squared and adapter.written_alone
        # The hot path reads the inner loss and its keys through plain attributes: a submodule
        # read through nn.Module's (and LossModule's) __getattr__ costs a few microseconds each.
        # ``set_keys`` edits this same keys object in place, so the priority key stays current.
        self.__dict__["_inner"] = loss_module
        self._inner_keys = loss_module.tensor_keys
        # LossModule's forward pre-hook warns when no target updater is registered on *this*
        # module; the updater belongs to the inner loss (whose own hook still checks it), and the
        # hook would only put every call on nn.Module's slow path.
        drop_updater_check(self)

    @classmethod
    def check_options(cls, **options: Any) -> dict[str, Any]:
        """The keyword options (all but ``loss_module``), with the defaults filled in and checked,
        before a loss exists (the trainer's config check calls it): a ``TypeError`` names a
        missing or unknown one, a ``ValueError`` a bad value (NaN included)."""
        given = bind_options(cls, options)
        correction, tau_min, tau_max = given["correction"], given["tau_min"], given["tau_max"]
        if correction not in CORRECTIONS:
            raise ValueError(
                f"correction must be one of {tuple(CORRECTIONS)}, got correction={correction!r}."
            )
        if not tau_min >= 0:  # also NaN
            raise ValueError(f"tau_min must be >= 0, got tau_min={tau_min}.")
        if tau_max is not None and not tau_max >= tau_min:
            raise ValueError(
                f"tau_max must be >= tau_min, got tau_max={tau_max} < tau_min={tau_min}; "
                "use tau_max=None for sqrt(batch size)."
            )
        return given

    @property
    def correction(self) -> str:
        """The correction's name (fixed at construction: the batch keys follow from it)."""
        return self._correction_name

    @property
    def priority_key(self) -> NestedKey:
        return self._inner_keys.priority

    @property
    def in_keys(self) -> list[NestedKey]:
        """The inner loss's keys plus the ones the correction reads from the batch."""
        extra = [getattr(self.tensor_keys, name) for name in self._correction.reads]
        return [*self.loss_module.in_keys, *extra]

    @property
    def out_keys(self) -> list[NestedKey]:
        """The inner loss's outputs, then the diagnostics (when :attr:`report_diagnostics`)."""
        if not self.report_diagnostics:
            return list(self.loss_module.out_keys)
        return [*self.loss_module.out_keys, "weight_mean", "weight_max", "ess", *self._correction.diagnostics]

    def make_value_estimator(self, *args, **kwargs):
        """Forwards to the inner loss (``gamma`` and the estimator live there)."""
        return self.loss_module.make_value_estimator(*args, **kwargs)

    def _abs_td_error(self, tensordict: TensorDictBase, written: torch.Tensor) -> torch.Tensor:
        """Turns the inner loss's written TD error into ``|d|`` under the priority key; ``[B]``.

        Detached: TorchRL 0.14.1's ``DiscreteCQLLoss`` writes its error with the graph attached.
        A squared error is ``>= 0`` (or NaN), so its square root needs no clamp; where the adapter
        says the written tensor is the batch's alone (``written_alone``), the root is taken in
        place (the same kernel, no new entry to validate and set).
        """
        if written.requires_grad:
            written = written.detach()
        elif self._written_alone:  # the batch's own entry: |d| in place, nothing to set
            return written.sqrt_().reshape(-1)
        if not self._squared:  # already abs(Q - y)
            return written.reshape(-1)
        abs_td = written.sqrt()
        tensordict.set(self._inner_keys.priority, abs_td)
        return abs_td.reshape(-1)

    @torch.no_grad()
    def td_error(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Fresh ``|td_error|`` of a batch without gradient (for sweeps); shape ``[B]``.

        Runs the adapter's critic pass (DDPG ``loss_value``, TD3 ``value_loss``, SAC
        ``qvalue_v2_loss``, ...; the whole loss for DQN and REDQ), writes ``|d|`` under the
        priority key as ``forward`` does, and restores the online networks' buffers (the running
        statistics a CrossQ BatchRenorm critic updates in train mode), so a sweep changes no
        state but the random number generator's.
        """
        with _buffers_restored(self.loss_module):
            written = self.adapter.td_error(self.loss_module, tensordict)
        abs_td = self._abs_td_error(tensordict, written)
        if not self._squared:  # a critic pass may return it without writing it (SAC)
            tensordict.set(self.priority_key, abs_td)
        return abs_td

    def _sample_weights(
        self, tensordict: TensorDictBase, abs_td: torch.Tensor, parts: bool
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor] | None]:
        """The weights ``u`` and, with ``parts``, the diagnostics of their parts (the correction's
        weight function, :mod:`~torchrl_impper.objectives.corrections`)."""
        return self._correction.weights(
            self.tensor_keys, tensordict, abs_td, self.tau_min, self.tau_max, parts
        )

    @staticmethod
    @torch.no_grad()
    def _diagnostics(weight: torch.Tensor, parts: dict[str, torch.Tensor] | None) -> dict[str, torch.Tensor]:
        stats = {
            "weight_mean": weight.mean(),
            "weight_max": weight.max(),
            "ess": effective_sample_size(weight),
        }
        if parts is not None:
            stats.update(
                w_mean=parts["w"].mean(),
                w_max=parts["w"].max(),
                v_mean=parts["v"].mean(),
                v_max=parts["v"].max(),
                clip_fraction=parts["clipped"].float().mean(),
            )
        return stats

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        per_sample = self._inner(tensordict)
        abs_td = self._abs_td_error(tensordict, tensordict.get(self._inner_keys.priority))
        diagnostics = self.report_diagnostics
        weight, parts = self._sample_weights(tensordict, abs_td, diagnostics)
        out = {}
        for key, value in per_sample.items():
            if key in self.weighted_keys:
                if value.shape[-1:] != weight.shape:
                    raise ValueError(
                        f"{type(self._inner).__name__} returned {key!r} of shape "
                        f"{tuple(value.shape)}: a weighted key needs the batch ({weight.numel()}) "
                        "as its last dimension; fix the adapter's critic_keys."
                    )
                out[key] = (weight * value).mean()  # [n_critics, B]: mean over critics too
            elif is_non_tensor(value):  # alpha, entropy (scalar_output_mode="non_tensor")
                out[key] = value.data
            elif value.is_floating_point() and value.ndim:
                out[key] = value.mean() if key.startswith("loss") else value.detach().mean()
            else:
                out[key] = value
        if diagnostics:
            out.update(self._diagnostics(weight, parts))
        return TensorDict(out, batch_size=[])


# LossModule's metaclass wraps every ``forward`` in TorchRL's exploration- and recurrent-mode
# contexts. The inner loss's own ``forward`` enters them for everything that can sample; the
# wrapper's arithmetic samples nothing, so its forward runs unwrapped (two contexts fewer a call).
ImpPERLoss.forward = unwrapped_forward(ImpPERLoss)  # type: ignore[method-assign]  # a deliberate patch (above)


@contextmanager
def _buffers_restored(loss: LossModule) -> Iterator[None]:
    """Restores the online networks' buffers (BatchNorm running statistics) on exit."""
    saved = [
        (buffer, buffer.clone())
        for name, buffer in loss.named_buffers()
        if name.split(".", 1)[0].endswith("_params") and not name.startswith("target_")
    ]
    try:
        yield
    finally:
        for buffer, value in saved:
            buffer.copy_(value)
