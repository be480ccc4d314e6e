"""What :class:`~torchrl_impper.ImpPERLoss` needs to know about each TorchRL loss: one table.

The correction reweights each sampled item's critic loss, :math:`L = \\frac1B \\sum_j u_j l_j`, and
needs the fresh :math:`|\\tilde\\delta_j| = |Q(s_j, a_j) - y_j|` of the same pass. TorchRL's
off-policy losses (0.14.1) differ in four ways, so each gets one frozen :class:`LossAdapter`:

* ``critic_keys``: the output keys holding the per-sample critic loss :math:`l_j`, always
  weighted. ``actor_keys`` are weighted only with ``weight_actor=True``; every other key (alpha,
  entropy, diagnostics) is averaged unweighted.
* ``written``: what the loss writes under ``tensor_keys.priority``, ``(Q - y)**2`` (``"squared"``)
  or ``abs(Q - y)`` (``"abs"``). The priority is :math:`|\\delta| = \\sqrt{\\delta^2}` or the value.
* ``critics``: how several critics combine in that value (TorchRL takes the max over critics).
* ``td_error``: ``(loss, batch) -> written value``, the critic's pass alone, for sweeps.

Lookup walks the class's MRO, so a subclass of ``SACLoss`` (e.g. ``TQCLoss``) gets SAC's entry; a
loss with none raises ``TypeError``. Add your own with :func:`register_loss_adapter`.

Randomness: SAC, CrossQ, CQL and TQC draw the target's next action :math:`a' \\sim \\pi(s')`, TD3
and TD3-BC draw target-policy noise, REDQ draws actions and its critic subset; their
:math:`|\\delta|` is stochastic. Each ``td_error`` runs the same code the loss's ``forward`` runs
before any other draw, so under the same seed the sweep and the training pass give the same
:math:`|\\delta|`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import (
    CQLLoss,
    CrossQLoss,
    DDPGLoss,
    DiscreteCQLLoss,
    DiscreteSACLoss,
    DQNLoss,
    IQLLoss,
    LossModule,
    REDQLoss,
    SACLoss,
    TD3BCLoss,
    TD3Loss,
)

TDErrorPass = Callable[[LossModule, TensorDictBase], torch.Tensor]
WRITTEN = ("squared", "abs")


@dataclass(frozen=True)
class LossAdapter:
    """How :class:`~torchrl_impper.ImpPERLoss` reads one loss class.

    Args:
        critic_keys: output keys of the per-sample critic losses (weighted). Each must have the
            batch as its last dimension (``[B]``, or ``[n_critics, B]``: the critics are averaged,
            as the loss's own ``reduction="mean"`` does).
        written: ``"squared"`` or ``"abs"``: what the loss writes under ``tensor_keys.priority``.
        td_error: ``(loss, batch) -> the written value`` without the actor or alpha losses where
            the loss allows it; see :func:`priority_from_forward`, :func:`priority_from_method`.
        actor_keys: weighted only when ``ImpPERLoss(weight_actor=True)``.
        critics: how the written value combines several critics (for the docs).
        check: ``check(loss)`` raises for configurations the adapter cannot serve.
        written_alone: the written tensor is one the loss makes for the batch alone (no output
            or graph holds it), so the wrapper may turn it into :math:`|\\delta|` in place
            instead of setting a new entry. ``False`` (the safe default) for a loss whose written
            value may share memory with its outputs.
    """

    critic_keys: tuple[str, ...]
    written: str
    td_error: TDErrorPass
    actor_keys: tuple[str, ...] = ()
    critics: str = "one critic"
    check: Callable[[LossModule], None] | None = None
    written_alone: bool = False

    def __post_init__(self) -> None:
        if not self.critic_keys or isinstance(self.critic_keys, str):
            raise ValueError(
                f"critic_keys must be a non-empty tuple of output keys, got {self.critic_keys!r}; "
                "e.g. critic_keys=('loss_qvalue',)."
            )
        if self.written not in WRITTEN:
            raise ValueError(f"written must be one of {WRITTEN}, got written={self.written!r}.")
        if not callable(self.td_error):
            raise TypeError(f"td_error must be callable (loss, batch) -> tensor, got {self.td_error!r}.")


def priority_from_forward(loss: LossModule, tensordict: TensorDictBase) -> torch.Tensor:
    """Runs the whole loss and reads what it wrote under ``tensor_keys.priority``."""
    loss(tensordict)
    return tensordict.get(loss.tensor_keys.priority)


def priority_from_method(name: str, *, metadata: bool = False, max_over_critics: bool = False) -> TDErrorPass:
    """A ``td_error`` pass that calls only ``loss.<name>(batch)``, the critic's loss.

    ``metadata=False`` reads the priority the method writes into the batch; ``metadata=True``
    reads the ``"td_error"`` entry of the metadata it returns, reduced with ``max(0)`` over a
    leading critic dimension when ``max_over_critics`` (as the loss's ``forward`` does).
    """

    def critic_pass(loss: LossModule, tensordict: TensorDictBase) -> torch.Tensor:
        _, info = getattr(loss, name)(tensordict)
        if not metadata:
            return tensordict.get(loss.tensor_keys.priority)
        error = info["td_error"]
        return error.max(0)[0] if max_over_critics else error

    critic_pass.__name__ = critic_pass.__qualname__ = name
    return critic_pass


def _refuse_sac_v1(loss: SACLoss) -> None:
    if loss.value_network_params is not None:  # SAC v1 keeps a value network
        raise ValueError(
            "ImpPERLoss does not support SACLoss with a value_network (SAC v1): its TD error "
            "(pred - target)**2 sends the first half of a batch to one Q-net and the second half to "
            "the other, so an item's |td| depends on its position in the batch, and sweeps need "
            "batches divisible by num_qvalue_nets. Build SACLoss(actor, qvalue) without "
            "value_network (SAC v2)."
        )


def _refuse_cql_lagrange(loss: CQLLoss) -> None:
    if loss.with_lagrange:
        raise ValueError(
            "ImpPERLoss does not support CQLLoss(with_lagrange=True): in TorchRL 0.14.1 its "
            "forward fails with reduction='none' (loss_alpha_prime is a scalar in a [B] "
            "TensorDict). Use with_lagrange=False."
        )


_ACTOR_AND_CRITICS: dict[str, Any] = {"actor_keys": ("loss_actor",), "critics": "max over critics"}

#: The table: loss class -> adapter (TorchRL 0.14.1 source, objectives/*.py).
_ADAPTERS: dict[type, LossAdapter] = {
    # DQNLoss writes (pred - target).pow(2).unsqueeze(-1), made under no_grad for the batch alone
    DQNLoss: LossAdapter(("loss",), "squared", priority_from_forward, written_alone=True),
    DDPGLoss: LossAdapter(
        ("loss_value",), "squared", priority_from_method("loss_value"), actor_keys=("loss_actor",)
    ),
    TD3Loss: LossAdapter(
        ("loss_qvalue",),
        "squared",
        priority_from_method("value_loss", metadata=True, max_over_critics=True),
        **_ACTOR_AND_CRITICS,
    ),
    TD3BCLoss: LossAdapter(
        ("loss_qvalue",),
        "squared",
        priority_from_method("qvalue_loss", metadata=True, max_over_critics=True),
        **_ACTOR_AND_CRITICS,
    ),
    SACLoss: LossAdapter(
        ("loss_qvalue",),
        "abs",
        priority_from_method("qvalue_v2_loss", metadata=True),
        check=_refuse_sac_v1,
        **_ACTOR_AND_CRITICS,
    ),
    DiscreteSACLoss: LossAdapter(
        ("loss_qvalue",), "abs", priority_from_method("qvalue_loss", metadata=True), **_ACTOR_AND_CRITICS
    ),
    CrossQLoss: LossAdapter(
        ("loss_qvalue",), "abs", priority_from_method("qvalue_loss", metadata=True), **_ACTOR_AND_CRITICS
    ),
    REDQLoss: LossAdapter(("loss_qvalue",), "squared", priority_from_forward, **_ACTOR_AND_CRITICS),
    IQLLoss: LossAdapter(
        ("loss_qvalue", "loss_value"),
        "squared",
        priority_from_method("qvalue_loss", metadata=True, max_over_critics=True),
        **_ACTOR_AND_CRITICS,
    ),
    CQLLoss: LossAdapter(
        ("loss_qvalue", "loss_cql"),
        "squared",
        priority_from_method("q_loss", metadata=True, max_over_critics=True),
        actor_keys=("loss_actor", "loss_actor_bc"),
        critics="max over critics",
        check=_refuse_cql_lagrange,
    ),
    DiscreteCQLLoss: LossAdapter(("loss_qvalue", "loss_cql"), "squared", priority_from_method("value_loss")),
}


def register_loss_adapter(loss_class: type, adapter: LossAdapter, *, replace: bool = False) -> LossAdapter:
    """Registers ``adapter`` for ``loss_class`` (and, through the MRO, its subclasses).

    ``replace=True`` overrides an existing entry (a built-in one included).
    """
    if not (isinstance(loss_class, type) and issubclass(loss_class, LossModule)):
        raise TypeError(f"loss_class must be a torchrl LossModule subclass, got {loss_class!r}.")
    if not isinstance(adapter, LossAdapter):
        raise TypeError(f"adapter must be a LossAdapter, got {type(adapter).__name__}.")
    if loss_class in _ADAPTERS and not replace:
        raise ValueError(
            f"{loss_class.__name__} already has an adapter ({_ADAPTERS[loss_class]}); pass "
            "replace=True to override it."
        )
    _ADAPTERS[loss_class] = adapter
    return adapter


def loss_adapter(loss_class: type) -> LossAdapter:
    """The adapter of ``loss_class``: its own entry, else its nearest registered base class's."""
    for klass in loss_class.__mro__:
        adapter = _ADAPTERS.get(klass)
        if adapter is not None:
            return adapter
    supported = ", ".join(sorted(k.__name__ for k in _ADAPTERS))
    raise TypeError(
        f"ImpPERLoss has no adapter for {loss_class.__name__}: it must know which output keys are "
        "the critic's per-sample TD losses and whether the TD error the loss writes is squared or "
        f"absolute, or it would return an unweighted loss. Supported: {supported}. For your own "
        f"off-policy loss: register_loss_adapter({loss_class.__name__}, LossAdapter(critic_keys="
        "('loss_...',), written='squared' or 'abs', td_error=priority_from_forward)) "
        "(see docs/api.md)."
    )
