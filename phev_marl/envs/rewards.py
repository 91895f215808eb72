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

The functions accept Python floats or numpy arrays (the batched env core calls
:func:`step_reward_terms` with one array of N vehicles per term).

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
    "soc_deficit",
    "soc_local_term",
    "soc_shaping_term",
    "soc_term",
    "soc_weight",
    "step_reward_terms",
]


def soc_deficit(soc: Number, soc_ref: Number) -> Number:
    """``max(0, soc_ref - soc)``: how far the SoC lies below its target (0 at or above it)."""
    if isinstance(soc, np.ndarray) or isinstance(soc_ref, np.ndarray):
        return np.where(soc < soc_ref, soc_ref - soc, 0.0)
    return soc_ref - soc if soc < soc_ref else 0.0


def soc_weight(soc: Number, soc_ref: float, beta_low: float) -> Number:
    """Eq. 23: ``beta = 0`` if ``soc >= soc_ref`` else ``beta_low``."""
    if isinstance(soc, np.ndarray):
        return np.where(soc >= soc_ref, 0.0, beta_low)
    return 0.0 if soc >= soc_ref else beta_low


def soc_term(soc: Number, soc_ref: float, beta_low: float) -> Number:
    """``-beta * |soc_ref - soc|`` (eq. 22 second term, eq. 26 ``r_local,1``); 0 at or above ``soc_ref``."""
    return -beta_low * soc_deficit(soc, soc_ref)


def global_term(p_loss_kw: Number, alpha: float, p_batt_internal_kw: Number | float = 0.0,
                equivalence_factor: float = 1.0) -> Number:
    """``r_global = -alpha * (P_loss + (s - 1) * P_batt)`` [kW]: eq. 25 scaled by ``alpha`` so it shares
    the unit of eq. 26; ``s = equivalence_factor = 1`` is the paper's ``-alpha * P_loss``.

    ``P_batt`` is the cells' chemical power (OCV x current, > 0 discharging). Over a step the fuel power
    is ``P_fuel = P_wheel + P_aux + P_loss_all - P_batt`` (``P_loss_all``: every loss, motors and
    brakes included), so ``P_loss_all + (s - 1) P_batt = P_fuel + s P_batt - P_wheel - P_aux``: with
    ``reward_includes_motor_losses`` the global term is ECMS's equivalent fuel power (factor ``s``)
    less the wheel and auxiliary power, which no controller changes while it follows the cycle
    (tested every step in ``tests/test_envs.py``). With ``s = 1`` a joule of cell
    energy costs nothing beyond its losses, although putting it back costs about ``1 / 0.36`` joules of
    fuel; ``s`` near ECMS's charge-sustaining factor prices it like the fuel it stands for
    (docs/env.md, "Rewards").

    Example:
        >>> round(global_term(10.0, 0.1, p_batt_internal_kw=20.0, equivalence_factor=2.5), 6)  # discharging
        -4.0
    """
    return -alpha * (p_loss_kw + (equivalence_factor - 1.0) * p_batt_internal_kw)


def engine_loss_term(loss_eng_kw: Number, alpha: float) -> Number:
    """``r_local,2 = -alpha * Loss_eng`` [kW] (eq. 26)."""
    return -alpha * loss_eng_kw


def soc_shaping_term(soc_before: Number, soc_after: Number, soc_ref: Number, beta_low: float, gamma: float) -> Number:
    """Potential-based shaping of the SoC deficit: ``gamma * Phi(soc_after) - Phi(soc_before)`` with
    ``Phi(soc) = -beta_low / (1 - gamma) * max(0, soc_ref - soc)`` (Ng, Harada and Russell, 1999).

    Example:
        >>> round(soc_shaping_term(0.27, 0.271, 0.28, 300.0, 0.99), 6)  # charging below the target
        32.7
    """
    return beta_low / (1.0 - gamma) * (soc_deficit(soc_before, soc_ref) - gamma * soc_deficit(soc_after, soc_ref))


def soc_local_term(soc_before: Number, soc_after: Number, soc_ref: Number, beta_low: float, shaping: float,
                   beta_high: float = 0.0) -> Number:
    """The SoC term every view uses: eq. 23 on the SoC after the step, plus the potential-based
    shaping :func:`soc_shaping_term` with discount ``shaping`` (0 = off, the paper's literal reward).

    ``beta_high > 0`` (an option; the paper's eq. 23 has 0) also charges a surplus above ``soc_ref``:
    ``-beta_high * max(0, soc - soc_ref)``, shaped the same way. ``P_loss`` prices stored charge at
    its losses only, not at the fuel that went into it, so without it charging above the target
    looks cheap to the learners (docs/env.md, "Rewards").

    Example:
        >>> round(soc_local_term(0.30, 0.301, 0.28, 300.0, 0.0, beta_high=100.0), 6)  # 0.021 above: -2.1
        -2.1
    """
    term = -beta_low * soc_deficit(soc_after, soc_ref)
    if shaping > 0.0:
        term = term + soc_shaping_term(soc_before, soc_after, soc_ref, beta_low, shaping)
    if beta_high > 0.0:  # a surplus is a deficit seen from the other side
        term = term - beta_high * soc_deficit(-soc_after, -soc_ref)
        if shaping > 0.0:
            term = term + soc_shaping_term(-soc_before, -soc_after, -soc_ref, beta_high, shaping)
    return term


def step_reward_terms(p_loss_kw: Number, loss_eng_kw: Number, soc_before: Number, soc_after: Number,
                      soc_ref: Number, alpha: float, beta_low: float, shaping: float, beta_high: float = 0.0,
                      p_batt_internal_kw: Number | float = 0.0, equivalence_factor: float = 1.0
                      ) -> tuple[Number, Number, Number]:
    """The three reward terms of one step: ``(r_global, r_soc, r_engine)``.

    ``r_global = -alpha * P_loss_kW`` (eq. 25; :func:`global_term` with the cells' chemical power
    ``p_batt_internal_kw`` priced at ``equivalence_factor``), ``r_soc`` = :func:`soc_local_term` (MG1's local term,
    eq. 26, and the SoC term of eq. 22), ``r_engine = -alpha * Loss_eng_kW`` (MG2's local term,
    eq. 26). The two-agent rewards are ``R_rel * r_global + r_soc`` (mg1) and ``R_rel * r_global +
    r_engine`` (mg2); the single-agent and joint reward is ``r_global + r_soc``. This is the one
    implementation of the rewards: every env view calls it (arrays of N vehicles, or floats).
    """
    return (global_term(p_loss_kw, alpha, p_batt_internal_kw, equivalence_factor),
            soc_local_term(soc_before, soc_after, soc_ref, beta_low, shaping, beta_high),
            engine_loss_term(loss_eng_kw, alpha))


def agent_rewards(p_loss_kw: Number, loss_eng_kw: Number, soc: Number, soc_ref: float, alpha: float,
                  beta_low: float, relevance_ratio: float) -> tuple[Number, Number, Number]:
    """Eq. 24-26 without shaping: ``(r_mg1, r_mg2, r_global)`` with ``r_i = R_rel * r_global + r_local_i``.

    Args:
        p_loss_kw: power loss of the step, kW (the paper's ``Loss_eng + Loss_batt``, or more).
        loss_eng_kw: engine loss of the step, kW (fuel power minus shaft power).
        soc: SoC after the step.
        soc_ref: SoC target.
        alpha: power scaling, 1/kW.
        beta_low: SoC weight below ``soc_ref``.
        relevance_ratio: ``R_rel``, the weight of the global term in each agent's reward.
    """
    r_global, r_soc, r_eng = step_reward_terms(p_loss_kw, loss_eng_kw, soc, soc, soc_ref, alpha, beta_low, 0.0)
    shared = relevance_ratio * r_global
    return shared + r_soc, shared + r_eng, r_global


def single_agent_reward(p_loss_kw: Number, soc: Number, soc_ref: float, alpha: float, beta_low: float) -> Number:
    """Eq. 22 without shaping: ``r = -alpha * P_loss - beta * |soc_ref - soc|`` (also the joint env's reward)."""
    r_global, r_soc, _ = step_reward_terms(p_loss_kw, 0.0, soc, soc, soc_ref, alpha, beta_low, 0.0)
    return r_global + r_soc
