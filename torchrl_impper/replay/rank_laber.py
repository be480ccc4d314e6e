"""Rank-based LaBER (beyond the paper; issue #49): a two-stage draw that moves rank-based PER's
draws toward the fresh ranks at :math:`mB` forward passes a step, with no sweep.

**Stage 1.** :math:`M = mB` candidates :math:`L` by rank-based PER's own stratified draw
(:class:`~torchrl_impper.RankBasedSampler`, one from each of :math:`M` segments of equal mass),
so slot :math:`i` is in :math:`L` :math:`M p_i` times in expectation, with
:math:`p_i = r_i^{-\\alpha} / \\sum_k r_k^{-\\alpha}` the stored rank law.

**Stage 2.** The candidates' fresh :math:`|\\tilde\\delta_j|` come from one no-grad pass of the
network (``priority_fn``). Each candidate's fresh rank is estimated as the rank an update to
:math:`|\\tilde\\delta_j|` would get, :math:`\\hat r_j = 1 + \\#\\{i : |\\delta_i| > |\\tilde\\delta_j|\\}`
against the stored errors of the last re-sort (:meth:`RankBasedSampler.update_priority`'s rule),
and :math:`B` of them are kept with replacement, by sampling-importance-resampling toward the
target :math:`\\tilde\\pi_j = \\hat r_j^{-\\alpha}`:

.. math::  P(\\text{keep } j \\mid L) = \\frac{w_j}{\\sum_{k \\in L} w_k}, \\qquad
           w_j = \\frac{\\tilde\\pi_j}{p_j}.

**Weights.** :math:`\\hat q_j = p_j w_j / \\overline{w}_L = \\tilde\\pi_j / \\overline{w}_L`
(:math:`\\overline{w}_L` the mean over the :math:`M` candidates) estimates the law the kept item is
drawn from; the batch's ``priority_weight`` is rank-based PER's weight on it,
:math:`(\\hat q_j / p_{\\min})^{-\\beta}`, with :math:`p_{\\min}` the stored law's smallest
probability (which for a rank law is :math:`N^{-\\alpha}` over the normaliser, whatever the order).
At :math:`\\beta = 1` the weighted loss is unbiased for the memory's mean loss up to that constant:

.. math::  E\\Big[\\frac{l_J}{\\hat q_J}\\Big]
           = E_L\\Big[\\sum_{j \\in L} \\frac{w_j}{\\sum_L w} \\cdot \\frac{\\sum_L w}{M p_j w_j} l_j\\Big]
           = \\frac{1}{M} \\sum_i E[\\#_L(i)] \\frac{l_i}{p_i} = \\sum_i l_i,

since :math:`E[\\#_L(i)] = M p_i` for the stratified draw as for an i.i.d. one; so
:math:`E[u_J l_J] = p_{\\min} \\sum_i l_i` for any :math:`m`. As :math:`m \\to \\infty` the kept
items follow :math:`\\tilde\\pi / \\sum_i \\tilde\\pi_i`, the rank law of the estimated fresh
ranks; at :math:`m = 1` the draw is stage 1's reweighted.

**Refresh.** With ``write_candidates`` (the default) the :math:`M` fresh errors are written as
priorities after the draw (:meth:`RankBasedSampler.update_priority`), so each step refreshes
:math:`M` stored errors instead of the :math:`B` the learner writes.
"""

from __future__ import annotations

import torch
from torchrl.data.replay_buffers.storages import Storage

from torchrl_impper.replay.checks import check_positive_int
from torchrl_impper.replay.laber import FreshPrioritySampler, PriorityFn
from torchrl_impper.replay.rank import RankBasedSampler


class RankLaBERSampler(FreshPrioritySampler, RankBasedSampler):
    """Rank-based PER whose batch is kept from ``factor`` x as many candidates by fresh ranks.

    The module docstring gives the law and the weights. Ranks, re-sorts, checkpoints and
    ``update_priority`` are :class:`~torchrl_impper.RankBasedSampler`'s.

    Args:
        max_capacity, alpha, beta, eps: as :class:`~torchrl_impper.RankBasedSampler`.

    Keyword Args:
        factor: :math:`m`, candidates per kept item (default 4, LaBER's on Atari and MinAtar).
        write_candidates: write the candidates' fresh :math:`|\\tilde\\delta|` as their priorities
            after each draw (default ``True``).
        resort_after, reduction: as :class:`~torchrl_impper.RankBasedSampler`.
        priority_fn: slots -> their fresh ``|td_error|``; :class:`~torchrl_impper.LaBERSchedule`
            sets it from the buffer and the loss's ``td_error``. Until it is set, ``sample`` raises.

    The batch carries ``priority_weight`` :math:`(\\hat q_j / p_{\\min})^{-\\beta}` and
    ``stored_probability`` :math:`p_j`, stage 1's law.
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        *,
        factor: int = 4,
        write_candidates: bool = True,
        resort_after: float = 1.0,
        reduction: str = "max",
        priority_fn: PriorityFn | None = None,
    ) -> None:
        self.factor = check_positive_int("factor", factor)
        if not isinstance(write_candidates, bool):
            raise ValueError(
                f"write_candidates must be true or false, got write_candidates={write_candidates!r}."
            )
        self.write_candidates = write_candidates
        super().__init__(max_capacity, alpha, beta, eps, resort_after=resort_after, reduction=reduction)
        self.priority_fn = priority_fn

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        with self._refused_draw_changes_nothing():
            slots, stored, root = self._draw(storage, self.factor * batch_size)  # stored: r^-alpha
            fresh = self._fresh(torch.from_numpy(slots))
        keys = fresh.numpy()
        ranks = self._rank_against_sort(keys)  # r_hat: the rank an update to |d~| gets
        target = self._weights[ranks - 1]  # r_hat^-alpha
        ratio = target / stored  # w_j / root: the root cancels in the draw and in q_hat
        pick = torch.multinomial(torch.from_numpy(ratio), batch_size, replacement=True, generator=self._rng)
        kept = pick.numpy()
        lowest = self._min_tree.query(0, self._max_capacity)  # p_min x root
        fresh_law = target[kept] / (root * ratio.mean())  # q_hat_j = pi_j / mean_L(w)
        info = {
            "stored_probability": torch.from_numpy(stored[kept] / root),
            "priority_weight": torch.from_numpy((fresh_law * root / lowest) ** -self._beta),
        }
        if self.write_candidates:  # update_priority's write, its checks and rank search done above
            self._store(slots, keys, ranks, float(keys.max()))
        return torch.from_numpy(slots[kept]), info

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(alpha={self._alpha}, beta={self._beta}, factor={self.factor}, "
            f"write_candidates={self.write_candidates}, resort_after={self.resort_after})"
        )
