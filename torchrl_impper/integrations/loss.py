"""The Imp-PER loss wrapper as TorchRL's trainers address a loss.

TorchRL's algorithm trainers reach into the loss they train: ``DQNTrainer`` syncs the collector's
policy from ``loss_module.value_network`` (or ``local_value_network``), ``SACTrainer`` from
``loss_module.actor_network``, and sets the reward/done/action keys with
``loss_module.set_keys(reward=..., done=..., terminated=..., action=...)``; ``SACTrainer`` also
hands the collector's action spec to ``loss_module._action_spec`` when the target entropy is
``"auto"``; ``Trainer._checkpoint_policy`` looks for the same network names
(``torchrl/trainers/algorithms/{dqn,sac}.py``, ``torchrl/trainers/trainers.py``). These live on
the loss that :class:`~torchrl_impper.ImpPERLoss` wraps, not on the wrapper.
:class:`ImpPERTrainerLoss` is that wrapper with exactly those names forwarded to the inner loss.
"""

from __future__ import annotations

from typing import Any

from torchrl_impper._torchrl_compat import action_spec, set_action_spec
from torchrl_impper.objectives import ImpPERLoss

# the attributes TorchRL 0.14.1's trainers read from their loss module
FORWARDED_NETWORKS = ("value_network", "local_value_network", "actor_network", "qvalue_network")


class ImpPERTrainerLoss(ImpPERLoss):
    """:class:`~torchrl_impper.ImpPERLoss` with the inner loss's networks and keys reachable.

    Reads of :data:`FORWARDED_NETWORKS` and of ``_action_spec`` go to the inner loss (and a
    write of ``_action_spec`` too); :meth:`set_keys` sets the wrapper's own keys and passes the
    rest (``reward``, ``done``, ``action``, ...) to the inner loss. Everything else is
    :class:`~torchrl_impper.ImpPERLoss`. Give target updaters the inner loss
    (``HardUpdate(loss.loss_module)``, or the ``impper_hard`` / ``impper_soft`` configs).

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> env = GymEnv("CartPole-v1")
        >>> actor = QValueActor(MLP(out_features=2, num_cells=[8]), in_keys=["observation"],
        ...                     spec=env.action_spec)
        >>> loss = ImpPERTrainerLoss(DQNLoss(actor, delay_value=True, action_space=env.action_spec))
        >>> loss.value_network is loss.loss_module.value_network
        True
        >>> loss.set_keys(reward="r", stored_probability="p")
        >>> loss.loss_module.tensor_keys.reward, loss.tensor_keys.stored_probability
        ('r', 'p')
    """

    def __getattr__(self, name: str) -> Any:
        try:
            return super().__getattr__(name)
        except AttributeError:
            if name in FORWARDED_NETWORKS:
                return getattr(self._modules["loss_module"], name)
            raise

    @property
    def _action_spec(self) -> Any:
        """The inner loss's action spec (``AttributeError`` if it keeps none); TorchRL's SAC and
        CQL trainers read and set it under this name."""
        return action_spec(self._modules["loss_module"])

    @_action_spec.setter
    def _action_spec(self, value: Any) -> None:
        set_action_spec(self._modules["loss_module"], value)

    def set_keys(self, **kwargs: Any) -> None:
        """Sets the wrapper's keys (``stored_probability``, ...) here and the others on the inner loss."""
        own_names = self._AcceptedKeys.__dataclass_fields__
        own = {key: value for key, value in kwargs.items() if key in own_names}
        inner = {key: value for key, value in kwargs.items() if key not in own_names}
        if own:
            super().set_keys(**own)
        if inner:
            self.loss_module.set_keys(**inner)
