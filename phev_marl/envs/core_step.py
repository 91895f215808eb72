"""The env core's step, compiled: the driving rules, the kernel step, the rewards, the observation and the
info of N vehicles in one numba call on preallocated arrays.

:class:`~phev_marl.envs.core.BatchedCore` keeps each vehicle's state in three packed arrays (float64
``fs``, int64 ``ints``, bool ``flags``, one row per vehicle, the columns below) and calls
:func:`advance_batch` once a step: at N = 1 every numpy call costs about a microsecond of fixed
overhead, and the step's fifty small array operations took most of a PettingZoo step
(docs/env.md, "Performance"). The physics is the simulator's own loop
(:func:`phev_marl.sim.kernel._step_serial`, called from here; from
:data:`~phev_marl.sim.kernel.PARALLEL_THRESHOLD` vehicles on the core runs
:func:`prepare_batch`, :func:`phev_marl.sim.kernel.step_batch`'s parallel loop and :func:`finish_batch`).

The rules are those of :class:`~phev_marl.envs.rules.DrivingRules`, the rewards those of
:func:`phev_marl.envs.rewards.step_reward_terms` and the observation that of
:class:`~phev_marl.envs.observation.ObservationLayout` (the numpy-only definitions the learned
controllers and the exported policies use), operation for operation: ``tests/test_core_step.py``
drives both over random actions for every preset and option and requires equal bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from phev_marl.envs.observation import AGENT_ID, SOC_OBS_SCALE
from phev_marl.envs.rules import CHARGE_CEILING_BAND, MG1_ON_THRESHOLD
from phev_marl.sim import kernel as _k
from phev_marl.sim.params import RPM_PER_RAD_PER_S

__all__ = ["ADVANCE_OK", "ADVANCE_OUTSIDE_EPISODE", "CYCLE_ROWS", "FLAG_COLUMNS", "FLOAT_COLUMNS", "INFO_KEYS",
           "INT_COLUMNS", "PARAMS", "advance_batch", "bound_overload", "finish_batch", "info_from_row", "observe_batch",
           "prepare_batch"]

INFO_KEYS: tuple[str, ...] = (
    "fuel_g", "fuel_corrected_g", "soc", "p_loss_kw", "loss_eng_kw", "loss_batt_kw", "mode", "t_dem_nm",
    "wheel_power_kw", "shortfall_nm", "eng_speed_rpm", "eng_torque_nm", "mg1_torque_nm", "mg2_torque_nm",
    "battery_power_kw", "r_global", "r_local", "action_clipped", "soc_initial", "engine_starts", "fuel_total_g",
    "distance_km",
)
"""Keys of every ``info`` dict, in order (the last columns of ``fs``)."""

FLOAT_COLUMNS: tuple[str, ...] = (
    "soc", "initial_soc", "soc_ref", "fuel_rate_sum_g_per_s", "prev_u_mg1", "prev_u_mg2",
    "r_global", "r_soc", "r_local_mg1", "r_engine", "r_local_mg2", "p_loss_kw", "loss_eng_kw",
    "reward_mg1", "reward_mg2", "reward_single",
    *(f"info_{key}" for key in INFO_KEYS),
)
"""Columns of the float state ``fs`` (N, len): the state, the last step's reward terms and rewards
(``reward_mg1``/``reward_mg2``: eq. 24; ``reward_single``: eq. 22), then the info (:data:`INFO_KEYS`)."""

INT_COLUMNS: tuple[str, ...] = ("k", "variant", "episode_steps", "n_clipped", "run_s", "engine_starts")
"""Columns of the int64 state ``ints``: steps driven, cycle variant, its steps, clipped actions, steps
the engine has run since its start (the rules' ``run_s``), engine starts."""

FLAG_COLUMNS: tuple[str, ...] = ("started", "failed", "engine_on", "blocked")
"""Columns of the bool state ``flags``: reset at least once, failed, the engine ran in the last step, at
the charge ceiling (the rules' ``engine_on`` and ``blocked``)."""

CYCLE_ROWS: tuple[str, ...] = ("speed_mps", "accel_mps2", "braking_soc", "distance_km")
"""Rows of the cycle table ``cyc`` (4, variants * (steps + 1)): step ``k`` of variant ``j`` at column
``j * (steps + 1) + k``."""

PARAMS: tuple[str, ...] = (
    "mg1_start_threshold", "mg1_min_load", "mg1_min_on_s", "has_ceiling", "charge_ceiling", "braking_soc",
    "alpha", "beta_low", "beta_high", "soc_shaping", "equivalence_factor", "motor_losses", "mg1_start_cost",
    "mg2_soc_term", "relevance_ratio", "start_loss_w", "dt_s", "start_fuel_g", "stride",
    "i_soc", "i_prev", "i_engine", "i_agent", "i_own", "ocv_varies", "capacity_c", "ocv_v", "fuel_per_j",
)
"""Entries of the parameter vector ``prm`` (the options as floats; flags 0/1; ``i_*`` the observation's
columns, -1 where a feature is not observed; ``fuel_per_j`` = the charge-equivalent efficiency times the
fuel's LHV, the divisor of the corrected fuel)."""

# Column indices as compile-time constants (numba reads module globals as constants).
(S_SOC, S_SOC0, S_REF, S_FUEL, S_U1, S_U2, S_RG, S_RSOC, S_RL1, S_RENG, S_RL2, S_PLOSS, S_LENG,
 S_R1, S_R2, S_RS) = range(16)
S_INFO = 16
(I_FUEL, I_FUEL_CORR, I_SOC, I_PLOSS, I_LENG, I_LBATT, I_MODE, I_TDEM, I_PWHEEL, I_SHORT, I_ERPM, I_ETQ,
 I_MG1TQ, I_MG2TQ, I_PBATT, I_RG, I_RL, I_CLIP, I_SOC0, I_STARTS, I_FTOT, I_DIST) = range(S_INFO, S_INFO + 22)
N_FLOAT = S_INFO + len(INFO_KEYS)
K_K, K_VAR, K_EP, K_CLIP, K_RUN, K_STARTS = range(6)
B_STARTED, B_FAILED, B_ENGINE, B_BLOCKED = range(4)
C_SPEED, C_ACCEL, C_BRAKE, C_DIST = range(4)
(P_THR, P_MINLOAD, P_MINON, P_HASCEIL, P_CEIL, P_BRAKESOC, P_ALPHA, P_BLOW, P_BHIGH, P_SHAPE, P_EQF, P_MOTOR,
 P_MG1COST, P_MG2SOC, P_RREL, P_STARTLOSS, P_DT, P_STARTFUEL, P_STRIDE, P_ISOC, P_IPREV, P_IENG, P_IAGENT,
 P_IOWN, P_OCVVAR, P_CAP, P_OCV, P_FUELJ) = range(28)
assert len(FLOAT_COLUMNS) == N_FLOAT and len(PARAMS) == P_FUELJ + 1


def _info_reader():
    """:func:`info_from_row`, generated from :data:`INFO_KEYS` (one dict display: 1.3-1.5x faster than
    ``dict(zip(INFO_KEYS, row[S_INFO:]))``, which an N = 1 view builds every step)."""
    items = ", ".join(f"{key!r}: row[{S_INFO + j}]" for j, key in enumerate(INFO_KEYS))
    namespace: dict = {}
    exec(f"def info_from_row(row):\n    return {{{items}}}\n", namespace)  # noqa: S102 (trusted, built from constants)
    fn = namespace["info_from_row"]
    fn.__doc__ = ("The info dict (:data:`INFO_KEYS`, in order) of one vehicle from its ``fs`` row as a list "
                  "(``fs[i].tolist()``).")
    fn.__module__ = __name__
    return fn


info_from_row = _info_reader()


def bound_overload(dispatcher, args):
    """``dispatcher``'s compiled overload for the numba types of ``args`` (compiled, or loaded from the
    cache, now), callable without the dispatcher's per-call type resolution: for an N = 1 view's step,
    the resolution of its fifteen arguments was 0.4-0.7 us of a 2.5-3 us call. It must only
    be called with arguments of exactly those types (the core's own arrays); where numba's compiled
    overloads do not expose their entry point, the dispatcher itself is returned.
    """
    import numba

    sig = tuple(numba.typeof(a) for a in args)
    try:
        dispatcher.compile(sig)
        return dispatcher.overloads[sig].entry_point
    except (AttributeError, KeyError, TypeError):  # another numba's internals: dispatch as usual
        return dispatcher

ADVANCE_OK = 0
ADVANCE_OUTSIDE_EPISODE = 1
""":func:`advance_batch`'s return codes (a code ``c >= 2`` is a NaN or inf action)."""

_THR = MG1_ON_THRESHOLD
_BAND = CHARGE_CEILING_BAND
_SOC_SCALE = SOC_OBS_SCALE
_ID_MG1 = AGENT_ID[0]
_RPM = RPM_PER_RAD_PER_S
_SERIES = float(_k.MODE_SERIES)
_F_SOC, _F_FUEL, _F_PLOSS, _F_LENG = _k.F_SOC, _k.F_FUEL_RATE_G_PER_S, _k.F_P_LOSS_W, _k.F_LOSS_ENG_W
_F_CHEM, _F_LMG1, _F_LMG2, _F_BRAKE = _k.F_P_BATT_INTERNAL_W, _k.F_LOSS_MG1_W, _k.F_LOSS_MG2_W, _k.F_P_BRAKE_W
_F_MODE, _F_LBATT, _F_TDEM, _F_PWHEEL = _k.F_MODE, _k.F_LOSS_BATT_W, _k.F_T_DEM_NM, _k.F_P_WHEEL_W
_F_SHORT, _F_ESPD, _F_ETQ = _k.F_SHORTFALL_NM, _k.F_ENG_SPEED_RAD_PER_S, _k.F_ENG_TORQUE_NM
_F_MG1TQ, _F_MG2TQ, _F_PBATT = _k.F_MG1_TORQUE_NM, _k.F_MG2_TORQUE_NM, _k.F_P_BATT_W


@njit(cache=True, inline="always")
def _deficit(soc, soc_ref):
    """``rewards.soc_deficit``: ``max(0, soc_ref - soc)`` (0 for NaN, as ``np.where``)."""
    return soc_ref - soc if soc < soc_ref else 0.0


@njit(cache=True, inline="always")
def _shaping(before, after, ref, beta, gamma):
    """``rewards.soc_shaping_term``."""
    return beta / (1.0 - gamma) * (_deficit(before, ref) - gamma * _deficit(after, ref))


@njit(cache=True, inline="always")
def _clip1(x):
    """``np.clip(x, -1, 1)`` (NaN stays NaN)."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


@njit(cache=True)
def _observe_info(kout, cyc, table, fs, ints, flags, prm, obs, i):
    """Vehicle ``i``'s observation (row ``i`` of ``obs``, ``ObservationLayout.state_features`` over the
    cycle table) and info (the info columns of ``fs``) for its state now."""
    k = ints[i, K_K]
    row = ints[i, K_VAR] * np.int64(prm[P_STRIDE]) + k
    for c in range(obs.shape[1]):
        obs[i, c] = table[row, c]
    soc = fs[i, S_SOC]
    i_soc = np.int64(prm[P_ISOC])
    if i_soc >= 0:
        seen = soc + cyc[C_BRAKE, row] if prm[P_BRAKESOC] != 0.0 else soc
        obs[i, i_soc] = _clip1((seen - fs[i, S_REF]) / _SOC_SCALE)
    i_prev = np.int64(prm[P_IPREV])
    if i_prev >= 0:
        obs[i, i_prev] = fs[i, S_U1]
        obs[i, i_prev + 1] = fs[i, S_U2]
    i_eng = np.int64(prm[P_IENG])
    if i_eng >= 0:
        obs[i, i_eng] = 1.0 if flags[i, B_ENGINE] else -1.0
    i_agent = np.int64(prm[P_IAGENT])
    if i_agent >= 0:
        obs[i, i_agent] = _ID_MG1
    i_own = np.int64(prm[P_IOWN])
    if i_own >= 0:
        obs[i, i_own] = fs[i, S_U1]

    # The info (BatchedCore.info_arrays): metrics.corrected_fuel_g for a constant OCV (the core computes
    # it in Python for an OCV curve), kernel outputs zero before the episode's first step.
    fuel_g = fs[i, S_FUEL] * prm[P_DT]
    fs[i, I_FUEL] = fuel_g
    if prm[P_OCVVAR] == 0.0:
        fs[i, I_FUEL_CORR] = fuel_g + (fs[i, S_SOC0] - soc) * prm[P_CAP] * prm[P_OCV] / prm[P_FUELJ]
    fs[i, I_SOC] = soc
    fs[i, I_PLOSS] = fs[i, S_PLOSS]
    fs[i, I_LENG] = fs[i, S_LENG]
    if k > 0:
        fs[i, I_LBATT] = kout[_F_LBATT, i] * 1e-3
        fs[i, I_MODE] = kout[_F_MODE, i]
        fs[i, I_TDEM] = kout[_F_TDEM, i]
        fs[i, I_PWHEEL] = kout[_F_PWHEEL, i] * 1e-3
        fs[i, I_SHORT] = kout[_F_SHORT, i]
        fs[i, I_ERPM] = kout[_F_ESPD, i] * _RPM
        fs[i, I_ETQ] = kout[_F_ETQ, i]
        fs[i, I_MG1TQ] = kout[_F_MG1TQ, i]
        fs[i, I_MG2TQ] = kout[_F_MG2TQ, i]
        fs[i, I_PBATT] = kout[_F_PBATT, i] * 1e-3
    else:
        for c in (I_LBATT, I_MODE, I_TDEM, I_PWHEEL, I_SHORT, I_ERPM, I_ETQ, I_MG1TQ, I_MG2TQ, I_PBATT):
            fs[i, c] = 0.0
    fs[i, I_RG] = fs[i, S_RG]
    fs[i, I_RL] = fs[i, S_RL1]
    fs[i, I_CLIP] = float(ints[i, K_CLIP])
    fs[i, I_SOC0] = fs[i, S_SOC0]
    starts = float(ints[i, K_STARTS])
    fs[i, I_STARTS] = starts
    fs[i, I_FTOT] = fuel_g + starts * prm[P_STARTFUEL]
    fs[i, I_DIST] = cyc[C_DIST, row]


@njit(cache=True)
def observe_batch(kout, cyc, table, fs, ints, flags, prm, obs, idx):
    """The observation and info of the vehicles ``idx`` (int64) for their state now (after a reset)."""
    for j in range(idx.size):
        _observe_info(kout, cyc, table, fs, ints, flags, prm, obs, idx[j])


@njit(cache=True)
def prepare_batch(cyc, fs, ints, flags, prm, u, n_checked, scratch):
    """The step's first half: check (and clip and count) the actions, then the driving rules' commands
    and the kernel's inputs into ``scratch`` (5, N): speed, acceleration, u_mg1, u_mg2, SoC. Returns
    :data:`ADVANCE_OK` or an error code (:func:`advance_batch`), nothing changed then."""
    n = fs.shape[0]
    for i in range(n):
        for j in range(n_checked):
            if not math.isfinite(u[i, j]):
                return 2 + 2 * i + j
    for i in range(n):
        if ints[i, K_K] >= ints[i, K_EP] or not flags[i, B_STARTED]:
            return ADVANCE_OUTSIDE_EPISODE
    stride = np.int64(prm[P_STRIDE])
    threshold, min_load, min_on_s = prm[P_THR], prm[P_MINLOAD], np.int64(prm[P_MINON])
    has_ceiling, ceiling_margin = prm[P_HASCEIL] != 0.0, prm[P_CEIL]
    for i in range(n):
        for j in range(n_checked):  # BatchedCore.check_actions
            x = u[i, j]
            if abs(x) > 1.0:
                ints[i, K_CLIP] += 1
                u[i, j] = 1.0 if x > 1.0 else -1.0
        row = ints[i, K_VAR] * stride + ints[i, K_K]
        soc = fs[i, S_SOC]
        scratch[0, i] = cyc[C_SPEED, row]
        scratch[1, i] = cyc[C_ACCEL, row]
        scratch[4, i] = soc
        # DrivingRules.commands: rules.sim_commands with engine_hold, then charge_guard.
        on_before = flags[i, B_ENGINE]
        g = 0.5 * (u[i, 0] + 1.0)
        if min_on_s > 0 and on_before and ints[i, K_RUN] < min_on_s:
            g = g if g >= _THR else _THR
        thr = _THR if on_before else threshold
        load = g if min_load == 0.0 else min_load + (1.0 - min_load) * g
        c1 = load if g >= thr else 0.0
        c2 = u[i, 1]
        if has_ceiling:
            seen = soc + cyc[C_BRAKE, row]
            ceiling = fs[i, S_REF] + ceiling_margin
            blocked = seen > ceiling - _BAND if flags[i, B_BLOCKED] else seen >= ceiling
            flags[i, B_BLOCKED] = blocked
            if blocked:
                c1 = 0.0
                c2 = c2 if c2 >= 0.0 else 0.0
        scratch[2, i] = c1
        scratch[3, i] = c2
    return ADVANCE_OK


@njit(cache=True)
def finish_batch(kout, cyc, table, fs, ints, flags, prm, u, scratch, obs):
    """The step's second half, after the kernel wrote ``kout``: fuel, engine starts, the reward terms
    and rewards, the state, the observation and the info of every vehicle."""
    n = fs.shape[0]
    stride = np.int64(prm[P_STRIDE])
    alpha, beta_low, beta_high, shaping = prm[P_ALPHA], prm[P_BLOW], prm[P_BHIGH], prm[P_SHAPE]
    eqf, start_loss, rrel = prm[P_EQF], prm[P_STARTLOSS], prm[P_RREL]
    for i in range(n):
        row = ints[i, K_VAR] * stride + ints[i, K_K]
        soc_before = scratch[4, i]
        soc = kout[_F_SOC, i]
        fs[i, S_FUEL] += kout[_F_FUEL, i]
        p_loss_w = kout[_F_PLOSS, i]
        if prm[P_MOTOR] != 0.0:
            p_loss_w = p_loss_w + (kout[_F_LMG1, i] + kout[_F_LMG2, i] + kout[_F_BRAKE, i])
        # An engine start (off before, on now) burns start_fuel_g: an engine loss in P_loss and Loss_eng.
        on = kout[_F_MODE, i] >= _SERIES
        start = on and not flags[i, B_ENGINE]
        flags[i, B_ENGINE] = on
        ints[i, K_RUN] = (ints[i, K_RUN] + 1) * np.int64(on)  # rules.track_engine
        if start:
            ints[i, K_STARTS] += 1
        start_loss_w = start_loss if start else 0.0
        p_loss_kw = (p_loss_w + start_loss_w) * 1e-3
        loss_eng_kw = (kout[_F_LENG, i] + start_loss_w) * 1e-3
        fs[i, S_PLOSS] = p_loss_kw
        fs[i, S_LENG] = loss_eng_kw
        seen_before, seen_after = soc_before, soc
        if prm[P_BRAKESOC] != 0.0:
            seen_before = soc_before + cyc[C_BRAKE, row]
            seen_after = soc + cyc[C_BRAKE, row + 1]
        ref = fs[i, S_REF]
        # rewards.step_reward_terms: global_term, soc_local_term, engine_loss_term
        r_global = -alpha * (p_loss_kw + (eqf - 1.0) * (kout[_F_CHEM, i] * 1e-3))
        r_soc = -beta_low * _deficit(seen_after, ref)
        if shaping > 0.0:
            r_soc = r_soc + _shaping(seen_before, seen_after, ref, beta_low, shaping)
        if beta_high > 0.0:
            r_soc = r_soc - beta_high * _deficit(-seen_after, -ref)
            if shaping > 0.0:
                r_soc = r_soc + _shaping(-seen_before, -seen_after, -ref, beta_high, shaping)
        r_engine = -alpha * loss_eng_kw
        r_local_mg1 = r_soc - alpha * 1e-3 * start_loss_w if prm[P_MG1COST] != 0.0 else r_soc
        r_local_mg2 = r_engine + r_soc if prm[P_MG2SOC] != 0.0 else r_engine
        fs[i, S_RG], fs[i, S_RSOC], fs[i, S_RENG] = r_global, r_soc, r_engine
        fs[i, S_RL1], fs[i, S_RL2] = r_local_mg1, r_local_mg2
        shared = rrel * r_global  # eq. 24; the single-agent and joint reward: eq. 22
        fs[i, S_R1] = shared + r_local_mg1
        fs[i, S_R2] = shared + r_local_mg2
        fs[i, S_RS] = r_global + r_soc
        fs[i, S_U1] = u[i, 0]
        fs[i, S_U2] = u[i, 1]
        ints[i, K_K] += 1
        if math.isfinite(soc) and math.isfinite(p_loss_w):
            fs[i, S_SOC] = soc
        else:  # never in normal operation: the simulator keeps the state finite
            flags[i, B_FAILED] = True
        _observe_info(kout, cyc, table, fs, ints, flags, prm, obs, i)


@njit(cache=True)
def advance_batch(sc, tab, kidx, warm, kout, cyc, table, fs, ints, flags, prm, u, n_checked, scratch, obs):
    """Drive every vehicle's step ``k`` with the actions ``u`` (N, 2) and write its state, reward terms,
    rewards, observation and info; ``kout`` gets the kernel's outputs. One call: :func:`prepare_batch`,
    the kernel's serial loop, :func:`finish_batch` (from ``kernel.PARALLEL_THRESHOLD`` vehicles on, the
    core calls the three itself, with the kernel's parallel loop between them, so that a small batch
    never compiles that loop).

    The first ``n_checked`` columns of ``u`` are the agents' actions as given: NaN or inf returns a
    code ``c >= 2``: vehicle ``(c - 2) // 2``, column ``(c - 2) % 2``, nothing changed; values outside
    [-1, 1] are clipped in ``u`` and counted (``n_clipped``). A vehicle outside its episode returns
    :data:`ADVANCE_OUTSIDE_EPISODE`, nothing changed. ``scratch`` (5, N) holds the kernel's inputs.
    """
    code = prepare_batch(cyc, fs, ints, flags, prm, u, n_checked, scratch)
    if code != ADVANCE_OK:
        return code
    _k._step_serial(sc, tab, kidx, scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], warm, warm, kout)
    finish_batch(kout, cyc, table, fs, ints, flags, prm, u, scratch, obs)
    return ADVANCE_OK
