"""Imp-PER's sample weights as pure functions (Algorithm 1, lines 21-23).

For a sampled item ``j`` with fresh TD error :math:`\\tilde\\delta_j`, stored probability
:math:`p_j` and predicted normaliser :math:`\\tilde Z`:

.. math::

    q_j = \\frac{(|\\tilde\\delta_j| + \\epsilon)^\\alpha}{\\tilde Z}, \\qquad
    w_j = \\operatorname{clip}\\!\\left(\\frac{q_j}{p_j}, \\tau_{\\min}, \\tau_{\\max}\\right), \\qquad
    v_j = \\left(\\frac{q_j}{\\min_q}\\right)^{-\\beta},

and the loss is :math:`\\frac{1}{B} \\sum_j w_j v_j l_j` (eq. 12). ``w`` corrects the stale
sampling distribution towards the real one (eq. 11); ``v`` is PER's importance weight taken
under the real distribution.
"""

from __future__ import annotations

from typing import NamedTuple

import torch


class ImpPERWeights(NamedTuple):
    """The weights of one batch (all without gradient)."""

    real_probability: torch.Tensor  # q_j
    importance: torch.Tensor  # w_j, truncated
    per: torch.Tensor  # v_j
    clipped: torch.Tensor  # bool: w_j hit tau_min or tau_max


@torch.no_grad()
def impper_weights(
    abs_td_error: torch.Tensor,
    stored_probability: torch.Tensor,
    predicted_sum: torch.Tensor | float,
    min_q: torch.Tensor | float,
    *,
    alpha: torch.Tensor | float,
    eps: torch.Tensor | float,
    beta: torch.Tensor | float,
    tau_min: float = 0.0,
    tau_max: float | None = None,
) -> ImpPERWeights:
    """Computes :math:`q`, :math:`w` and :math:`v` for one batch.

    Args:
        abs_td_error: fresh :math:`|\\tilde\\delta_j|`, shape ``[B]``.
        stored_probability: :math:`p_j` at draw time, shape ``[B]``.
        predicted_sum: :math:`\\tilde Z`.
        min_q: the (estimated) smallest real probability.
        alpha, eps, beta: the sampler's exponent, offset and importance exponent.
        tau_min, tau_max: truncation of :math:`w`; ``tau_max=None`` means :math:`\\sqrt{B}`
            (Ionides' rate, as in the paper).

    Examples:
        >>> import torch
        >>> td = torch.tensor([1.0, 3.0])
        >>> p = (td ** 0.5) / (td ** 0.5).sum()  # stored priorities are fresh
        >>> out = impper_weights(td, p, (td ** 0.5).sum(), p.min(), alpha=0.5, eps=0.0, beta=1.0)
        >>> out.importance.tolist(), [round(x, 4) for x in out.per.tolist()]
        ([1.0, 1.0], [1.0, 0.5774])
    """
    tau_max = truncation(abs_td_error, tau_max)
    q, ratio, w, v = weight_terms(
        abs_td_error, stored_probability, predicted_sum, min_q, alpha, eps, beta, tau_min, tau_max
    )
    return ImpPERWeights(q, w, v, (ratio < tau_min) | (ratio > tau_max))


def truncation(abs_td_error: torch.Tensor, tau_max: float | None) -> float:
    """:math:`\\tau_{\\max}`, with ``None`` meaning :math:`\\sqrt{B}`."""
    return float(abs_td_error.numel()) ** 0.5 if tau_max is None else tau_max


def weight_terms(
    abs_td_error: torch.Tensor,
    stored_probability: torch.Tensor,
    predicted_sum: torch.Tensor | float,
    min_q: torch.Tensor | float,
    alpha: torch.Tensor | float,
    eps: torch.Tensor | float,
    beta: torch.Tensor | float,
    tau_min: float,
    tau_max: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:math:`(q, q/p, w, v)`: the arithmetic of :func:`impper_weights`, without its ``no_grad``
    context or the clipped mask, for callers whose inputs carry no graph (``ImpPERLoss``'s hot
    path). :func:`impper_weights` runs it, so the two agree bit for bit."""
    q = (abs_td_error + eps) ** alpha / predicted_sum
    ratio = q / stored_probability
    return q, ratio, ratio.clamp(tau_min, tau_max), (q / min_q) ** (-beta)


def rank_weight_terms(
    rank: torch.Tensor,
    stored_probability: torch.Tensor,
    normaliser: torch.Tensor | float,
    min_q: torch.Tensor | float,
    alpha: torch.Tensor | float,
    beta: torch.Tensor | float,
    tau_min: float,
    tau_max: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rank-based Imp-PER's :math:`(q, q/p, w, v)` from each item's (estimated) fresh rank:

    .. math::  q_j = \\frac{\\operatorname{rank}_j^{-\\alpha}}{Z_N}, \\qquad
               w_j = \\operatorname{clip}(q_j / p_j, \\tau_{\\min}, \\tau_{\\max}), \\qquad
               v_j = (q_j / \\min_q)^{-\\beta},

    with :math:`Z_N = \\sum_{k \\le N} k^{-\\alpha}` and :math:`\\min_q = N^{-\\alpha} / Z_N`.

    Examples:
        >>> import torch
        >>> z = 1 + 1 / 2 + 1 / 3  # N = 3, alpha = 1
        >>> q, ratio, w, v = rank_weight_terms(torch.tensor([1.0, 3.0]), torch.tensor([1 / z, 1 / (3 * z)]),
        ...                                    z, 1 / (3 * z), 1.0, 1.0, 0.0, 2.0)
        >>> w.tolist(), [round(x, 4) for x in v.tolist()]
        ([1.0, 1.0], [0.3333, 1.0])
    """
    q = rank ** (-alpha) / normaliser
    ratio = q / stored_probability
    return q, ratio, ratio.clamp(tau_min, tau_max), (q / min_q) ** (-beta)


def self_normalised_terms(
    abs_td_error: torch.Tensor,
    stored_probability: torch.Tensor,
    alpha: torch.Tensor | float,
    eps: torch.Tensor | float,
    beta: torch.Tensor | float,
    tau_min: float,
    tau_max: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Self-normalised Imp-PER (a variant beyond the paper): :math:`(\\hat r, w, v, u)` with

    .. math::

        P_j = (|\\tilde\\delta_j| + \\epsilon)^\\alpha, \\qquad
        \\hat Z = \\frac{1}{B} \\sum_k \\frac{P_k}{p_k}, \\qquad
        \\hat r_j = \\frac{P_j}{\\hat Z\\, p_j}, \\qquad
        w_j = \\operatorname{clip}(\\hat r_j, \\tau_{\\min}, \\tau_{\\max}),

    .. math::

        v_j = \\left(\\frac{P_j}{\\min_k P_k}\\right)^{-\\beta}, \\qquad
        u_j = \\frac{w_j v_j}{\\frac{1}{B} \\sum_k w_k v_k} .

    :math:`\\hat Z` is the importance-sampling estimate of :math:`Z = \\sum_i P_i` from the batch
    itself (unbiased under :math:`p`), so :math:`\\hat r_j` estimates :math:`q_j / p_j` and the
    truncation acts on it as Imp-PER's does on :math:`q_j / p_j`; :math:`v_j` takes the batch's
    minimum for :math:`\\min_q`. The predicted :math:`\\tilde Z` and :math:`\\min_q` appear nowhere:
    any constant factor of :math:`w` or :math:`v` cancels in :math:`u`, whose batch mean is 1.
    """
    priority = (abs_td_error + eps) ** alpha
    ratio = priority / stored_probability
    ratio = ratio / ratio.mean()
    w = ratio.clamp(tau_min, tau_max)
    v = (priority / priority.min()) ** (-beta)
    u = w * v
    return ratio, w, v, u / u.mean()


def effective_sample_size(weights: torch.Tensor) -> torch.Tensor:
    """Kish's effective sample size :math:`(\\sum u)^2 / \\sum u^2` of a batch's weights."""
    return weights.sum() ** 2 / (weights**2).sum().clamp_min(torch.finfo(weights.dtype).tiny)
