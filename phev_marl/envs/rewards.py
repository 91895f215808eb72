"""Reward terms of the paper (eq. 22-26), pure functions over floats or numpy arrays.

Every power term is in kW and multiplied by the same ``alpha`` [1/kW], so all power terms share one
unit; ``alpha = 1`` gives the paper's literal ``r_global = -P_loss`` (eq. 25). The SoC term is
``-beta * |soc_ref - soc|`` with ``beta = 0`` when ``soc >= soc_ref`` and ``beta_low`` below it
(eq. 23), ``soc`` being the SoC *after* the step.

Terms:

* ``r_global = -alpha * P_loss_kW`` (eq. 25, scaled);
* ``r_local_mg1 = -beta * |soc_ref - soc|`` (eq. 26, MG1's local term is the SoC term);
* ``r_local_mg2 = -alpha * Loss_eng_kW`` (eq. 26, MG2's local term is the engine-loss term);
* ``r_i = R_rel * r_global + r_local_i`` (eq. 24);
* single agent (eq. 22): ``r = -alpha * P_loss_kW - beta * |soc_ref - soc|``; the joint (one actor,
  two actions) env uses the same sum.

The functions accept Python floats (the envs' hot path: no numpy call, nothing allocated) or numpy
arrays (vectorised analysis, e.g. re-scoring a simulated trace).

Example:
    >>> from phev_marl.envs.rewards import agent_rewards
    >>> r_mg1, r_mg2, r_glob = agent_rewards(p_loss_kw=30.0, loss_eng_kw=28.0, soc=0.27, soc_ref=0.28,
    ...                                      alpha=0.1, beta_low=20.0, relevance_ratio=0.2)
    >>> round(r_glob, 6), round(r_mg1, 6), round(r_mg2, 6)
    (-3.0, -0.8, -3.4)
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

Number = TypeVar("Number", float, np.ndarray)

__all__ = [
    "agent_rewards",
    "engine_loss_term",
    "global_term",
    "single_agent_reward",
    "soc_term",
    "soc_weight",
]


def soc_weight(soc: Number, soc_ref: float, beta_low: float) -> Number:
    """Eq. 23: ``beta = 0`` if ``soc >= soc_ref`` else ``beta_low``."""
    if isinstance(soc, np.ndarray):
        return np.where(soc >= soc_ref, 0.0, beta_low)
    return 0.0 if soc >= soc_ref else beta_low


def soc_term(soc: Number, soc_ref: float, beta_low: float) -> Number:
    """``-beta * |soc_ref - soc|`` (eq. 22 second term, eq. 26 ``r_local,1``); 0 at or above ``soc_ref``."""
    return -soc_weight(soc, soc_ref, beta_low) * abs(soc_ref - soc)


def global_term(p_loss_kw: Number, alpha: float) -> Number:
    """``r_global = -alpha * P_loss`` [kW] (eq. 25 scaled by ``alpha`` so it shares the unit of eq. 26)."""
    return -alpha * p_loss_kw


def engine_loss_term(loss_eng_kw: Number, alpha: float) -> Number:
    """``r_local,2 = -alpha * Loss_eng`` [kW] (eq. 26)."""
    return -alpha * loss_eng_kw


def agent_rewards(p_loss_kw: Number, loss_eng_kw: Number, soc: Number, soc_ref: float, alpha: float,
                  beta_low: float, relevance_ratio: float) -> tuple[Number, Number, Number]:
    """Eq. 24-26: ``(r_mg1, r_mg2, r_global)`` with ``r_i = R_rel * r_global + r_local_i``.

    Args:
        p_loss_kw: power loss of the step, kW (the paper's ``Loss_eng + Loss_batt``, or more).
        loss_eng_kw: engine loss of the step, kW (fuel power minus shaft power).
        soc: SoC after the step.
        soc_ref: SoC target.
        alpha: power scaling, 1/kW.
        beta_low: SoC weight below ``soc_ref``.
        relevance_ratio: ``R_rel``, the weight of the global term in each agent's reward.
    """
    r_global = -alpha * p_loss_kw
    shared = relevance_ratio * r_global
    return shared + soc_term(soc, soc_ref, beta_low), shared - alpha * loss_eng_kw, r_global


def single_agent_reward(p_loss_kw: Number, soc: Number, soc_ref: float, alpha: float, beta_low: float) -> Number:
    """Eq. 22: ``r = -alpha * P_loss - beta * |soc_ref - soc|`` (also the joint env's reward)."""
    return -alpha * p_loss_kw + soc_term(soc, soc_ref, beta_low)


def soc_shaping_term(soc_before: Number, soc_after: Number, soc_ref: float, beta_low: float, gamma: float) -> Number:
    """Potential-based shaping of the SoC deficit: ``gamma * Phi(soc_after) - Phi(soc_before)`` with
    ``Phi(soc) = -beta_low / (1 - gamma) * max(0, soc_ref - soc)`` (Ng, Harada and Russell, 1999).

    Example:
        >>> round(soc_shaping_term(0.27, 0.271, 0.28, 300.0, 0.99), 6)  # charging below the target
        32.7
    """
    k = beta_low / (1.0 - gamma)
    before = np.maximum(soc_ref - np.asarray(soc_before, dtype=float), 0.0)
    after = np.maximum(soc_ref - np.asarray(soc_after, dtype=float), 0.0)
    out = k * (before - gamma * after)
    return float(out) if np.ndim(out) == 0 else out
