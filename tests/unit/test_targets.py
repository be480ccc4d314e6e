"""The foreach target updaters against the update rules and against TorchRL's own updaters."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ValueOperator
from torchrl.objectives import DDPGLoss, DQNLoss, HardUpdate, SoftUpdate

from torchrl_impper.trainers.targets import ForeachHardUpdate, ForeachSoftUpdate


class Critic(nn.Module):
    """Q(s, a) on the concatenation."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(5, 8), nn.Tanh(), nn.Linear(8, 1))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observation, action], -1))


def _ddpg_loss(seed: int) -> DDPGLoss:
    torch.manual_seed(seed)
    actor = nn.Sequential(nn.Linear(3, 8), nn.Tanh(), nn.Linear(8, 2))
    actor = TensorDictModule(actor, in_keys=["observation"], out_keys=["action"])
    critic = ValueOperator(Critic(), in_keys=["observation", "action"])
    return DDPGLoss(actor, critic, delay_actor=True, delay_value=True)


def _dqn_loss(seed: int) -> DQNLoss:
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, 2))
    net = ValueOperator(net, in_keys=["observation"], out_keys=["action_value"])
    return DQNLoss(net, delay_value=True, action_space="one-hot")


def _move_sources(loss, step: int) -> None:
    """Moves the online parameters as an optimiser would (in place), differently each step."""
    with torch.no_grad():
        for i, p in enumerate(loss.parameters()):
            p.add_(torch.sin(torch.arange(p.numel(), dtype=p.dtype) + step + i).reshape(p.shape))


def _pairs(loss) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(online, target) tensors of a TorchRL loss, matched by name."""
    buffers = dict(loss.named_buffers())
    out = []
    for name, p in loss.named_parameters():
        head, _, rest = name.partition(".")
        out.append((p, buffers[f"target_{head}.{rest}"]))
    return out


def test_soft_update_is_polyak_and_bit_identical_to_torchrl() -> None:
    tau = 0.01
    ours, theirs = _ddpg_loss(0), _ddpg_loss(0)
    fast, slow = ForeachSoftUpdate(ours, tau=tau), SoftUpdate(theirs, tau=tau)
    for step in range(5):
        _move_sources(ours, step)
        _move_sources(theirs, step)
        before = [(s.detach().clone(), t.clone()) for s, t in _pairs(ours)]
        fast.step()
        slow.step()
        after_ours, after_theirs = [t for _, t in _pairs(ours)], [t for _, t in _pairs(theirs)]
        for (source, target), a, b in zip(before, after_ours, after_theirs, strict=True):
            torch.testing.assert_close(a, (1 - tau) * target + tau * source)  # the Polyak rule
            assert torch.equal(a, b)
    assert fast.state_dict() == slow.state_dict()


@pytest.mark.parametrize("interval", [1, 3])
def test_hard_update_copies_every_interval_plus_one_steps_as_torchrl(interval: int) -> None:
    ours, theirs = _dqn_loss(0), _dqn_loss(0)
    fast = ForeachHardUpdate(ours, value_network_update_interval=interval)
    slow = HardUpdate(theirs, value_network_update_interval=interval)
    for step in range(3 * (interval + 1) + 1):
        _move_sources(ours, step)
        _move_sources(theirs, step)
        stale = [t.clone() for _, t in _pairs(ours)]
        fast.step()
        slow.step()
        copies = (step + 1) % (interval + 1) == 0  # TorchRL copies when its counter reaches the interval
        for (source, target), old in zip(_pairs(ours), stale, strict=True):
            assert torch.equal(target, source.detach() if copies else old)
        for (_, a), (_, b) in zip(_pairs(ours), _pairs(theirs), strict=True):
            assert torch.equal(a, b)
        assert fast.state_dict() == slow.state_dict()


def test_updaters_follow_a_loss_loaded_in_place() -> None:
    """``load_state_dict`` writes into the same storage, so the cached lists see it."""
    loss, donor = _ddpg_loss(0), _ddpg_loss(1)
    updater = ForeachSoftUpdate(loss, tau=0.5)
    updater.step()
    loss.load_state_dict(donor.state_dict())
    updater.step()
    for (source, target), (donor_source, donor_target) in zip(_pairs(loss), _pairs(donor), strict=True):
        assert torch.equal(source, donor_source)
        torch.testing.assert_close(target, 0.5 * donor_target + 0.5 * donor_source)
