"""``annealing_step``: TorchRL's per-frame epsilon annealing, skipped once it can no longer move."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import Bounded, OneHot
from torchrl.modules import EGreedyModule, OrnsteinUhlenbeckProcessModule

from torchrl_impper.trainers.agent import annealing_step

BATCHES = [1, 7, 3, 10, 1, 20, 5, 1, 30]  # 78 frames, across the end of every schedule below


def egreedy(eps_init: float = 1.0, eps_end: float = 0.05, frames: int = 25) -> EGreedyModule:
    return EGreedyModule(OneHot(2), eps_init=eps_init, eps_end=eps_end, annealing_num_steps=frames)


def ou(eps_end: float, frames: int) -> OrnsteinUhlenbeckProcessModule:
    spec = Bounded(-1.0, 1.0, (2,))
    return OrnsteinUhlenbeckProcessModule(spec, eps_end=eps_end, annealing_num_steps=frames)


SCHEDULES = {
    "DQN's epsilon": egreedy,
    "DDPG's annealed OU": lambda: ou(0.1, 30),
    "DDPG's unannealed OU": lambda: ou(1.0, 1),
    "a schedule longer than the run": lambda: egreedy(frames=1000),
}


@pytest.mark.parametrize("name", SCHEDULES)
def test_it_leaves_epsilon_where_torchrls_step_does(name: str) -> None:
    """Batch after batch, the same epsilon as the module's own ``step``, bit for bit."""
    ours, theirs = SCHEDULES[name](), SCHEDULES[name]()
    step = annealing_step(ours)
    for frames in BATCHES:
        step(frames)
        theirs.step(frames)
        assert torch.equal(ours.eps, theirs.eps), frames


def test_it_skips_the_frames_once_epsilon_is_at_its_end() -> None:
    """Past the schedule's end (25 frames) ``step`` is not called, and epsilon is eps_end; where
    the end is not reached, every batch is stepped."""
    calls: list[int] = []

    def counted(module):
        own = module.step
        module.step = lambda frames: (calls.append(frames), own(frames))[1]
        return module

    greedy = counted(egreedy())
    step = annealing_step(greedy)
    for frames in BATCHES:
        step(frames)
    assert calls == BATCHES[:6]  # frames 1-42 stepped (the end is reached in the sixth batch), no more
    assert float(greedy.eps) == pytest.approx(0.05)
    calls.clear()
    step = annealing_step(counted(SCHEDULES["a schedule longer than the run"]()))
    for frames in BATCHES:
        step(frames)
    assert calls == BATCHES
