"""Equivalent consumption minimisation (ECMS): constant (bisection-tuned) and adaptive (SoC feedback).

Every step, the controller evaluates a grid of candidate commands ``(u_mg1, u_mg2)`` with ONE batched
kernel call at the current SoC and picks the candidate of least equivalent fuel rate

    m_eq = fuel_rate_g_per_s + s * p_batt_internal_w / LHV + start_fuel_g / START_HOLD_S * [starts]   [g/s]

where ``p_batt_internal_w`` is the chemical power leaving the cells (> 0 discharging; OCV x current)
and ``LHV`` the fuel's lower heating value [J/g]. ``s`` (dimensionless) prices one joule of battery
energy in joules of fuel; ``1 / vehicle.charge_equivalent_efficiency`` (about 2.76) is the price the
SoC-corrected fuel metric uses. A candidate that runs the engine when it was off in the step before
(``[starts]``) is charged the vehicle's fuel per start (``engine.start_fuel_g``, the cost the summary
books) spread over ``START_HOLD_S`` = 30 s, and a started engine is then held on for that long (the
candidates that stop it are excluded while any that keeps it running is feasible): charged all in one
step, a myopic controller never starts (or, at a higher factor, never stops) and no factor sustains
the charge. Candidates that do not follow the cycle as well as the best one (shortfall) are excluded.
Definitions: docs/baselines.md.

Example:
    >>> from phev_marl.control.ecms import ECMSController
    >>> from phev_marl.sim import simulate
    >>> from phev_marl.cycles import load
    >>> res = simulate(ECMSController(equivalence_factor=2.8), load("udds").segment(0, 200), 0.3)
    >>> res.summary["shortfall_steps"]
    0
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._validate import number
from phev_marl.control.base import (
    CLAMP_TIE_BREAK_G_PER_S,
    BaseController,
    CandidateEvaluator,
    action_grid,
    candidate_tables,
    clamped_mask,
    feasible_mask,
)
from phev_marl.sim.kernel import F_FUEL_RATE_G_PER_S, F_MODE, F_P_BATT_INTERNAL_W, MODE_EV
from phev_marl.sim.core import Simulator
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import ControllerInput, SimResult, reset_if_resized, simulate
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["AdaptiveECMSController", "ECMSController", "ECMSTuning", "tune_equivalence_factor"]

START_HOLD_S = 30.0
"""Seconds over which ECMS spreads a start's fuel and for which it then keeps the engine on (the rule-based
controller's ``min_on_s``; FASTSim's 2016 Prius ``minFcTimeOn`` is 30.3 s)."""
DEFAULT_N_U1 = 21
DEFAULT_N_U2 = 11
CHARGE_SUSTAIN_TOL = 0.005


class _ECMSBase(BaseController):
    """Shared machinery: the candidate grid, one batched evaluation per vehicle and step."""

    def __init__(self, n_u1: int = DEFAULT_N_U1, n_u2: int = DEFAULT_N_U2, vehicle: Vehicle | None = None) -> None:
        super().__init__()
        self.n_u1, self.n_u2 = int(n_u1), int(n_u2)
        self.cand_u1, self.cand_u2 = action_grid(self.n_u1, self.n_u2)
        self._vehicle = vehicle
        self._ev: CandidateEvaluator | None = None
        self._cost = np.zeros(self.cand_u1.size)

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        super().reset(n, cycle, vehicle)
        if self._ev is None or self._ev.sim.vehicle is not vehicle:
            self._ev = CandidateEvaluator(Simulator(vehicle), self.cand_u1, self.cand_u2)
        self._lhv = vehicle.engine.fuel_lhv_j_per_g
        self._start_g_per_s = vehicle.engine.start_fuel_g / START_HOLD_S
        self._dt = vehicle.dt_s
        self._on_s = np.zeros(n)

    @abc.abstractmethod
    def _factor(self, obs: ControllerInput, i: int) -> float:
        """The equivalence factor ``s`` for vehicle ``i`` at this step."""

    def _after_step(self, obs: ControllerInput) -> None:
        """Hook for per-step state updates (the adaptive integral)."""

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        reset_if_resized(self, obs, -1 if self._ev is None else self._u1.size)
        ev = self._ev
        for i in range(obs.soc.size):
            buf = ev.evaluate(obs.speed_mps[i], obs.accel_mps2[i], obs.soc[i])
            s = self._factor(obs, i)
            np.multiply(buf[F_P_BATT_INTERNAL_W], s / self._lhv, out=self._cost)
            self._cost += buf[F_FUEL_RATE_G_PER_S]
            self._cost[clamped_mask(buf)] += CLAMP_TIE_BREAK_G_PER_S
            on = buf[F_MODE] != MODE_EV
            if obs.last is None or obs.last.mode[i] == MODE_EV:
                self._cost[on] += self._start_g_per_s          # this candidate starts the engine
            self._cost[~feasible_mask(buf)] = np.inf
            if 0.0 < self._on_s[i] < START_HOLD_S and np.isfinite(np.min(np.where(on, self._cost, np.inf))):
                self._cost[~on] = np.inf                       # hold a started engine on
            j = int(np.argmin(self._cost))
            self._on_s[i] = self._on_s[i] + self._dt if on[j] else 0.0
            self._u1[i] = self.cand_u1[j]
            self._u2[i] = self.cand_u2[j]
        self._after_step(obs)
        return self._u1, self._u2


class ECMSController(_ECMSBase):
    """ECMS with a constant equivalence factor ``s``.

    Args:
        equivalence_factor: ``s`` in ``m_eq = fuel_rate + s * P_batt_internal / LHV``, > 0.
        n_u1, n_u2: points of the candidate grid on [-1, 1] per command (default 21 x 11).

    Use :func:`tune_equivalence_factor` (or :meth:`tuned`) to find the charge-sustaining ``s`` of a cycle.

    Example:
        >>> ctrl = ECMSController(equivalence_factor=2.5)
        >>> ctrl.name, ctrl.equivalence_factor
        ('ecms', 2.5)
    """

    name = "ecms"

    def __init__(self, equivalence_factor: float, n_u1: int = DEFAULT_N_U1, n_u2: int = DEFAULT_N_U2) -> None:
        number("equivalence_factor", equivalence_factor, low=0, low_open=True, hint="about 2-4")
        super().__init__(n_u1, n_u2)
        self.equivalence_factor = float(equivalence_factor)

    def _factor(self, obs: ControllerInput, i: int) -> float:
        return self.equivalence_factor

    @classmethod
    def tuned(cls, cycle: Any, initial_soc: float, vehicle: Vehicle | None = None, n_u1: int = DEFAULT_N_U1,
              n_u2: int = DEFAULT_N_U2, tol: float = CHARGE_SUSTAIN_TOL) -> tuple["ECMSController", "ECMSTuning"]:
        """A controller whose factor is bisection-tuned to be charge-sustaining on ``cycle``."""
        tuning = tune_equivalence_factor(cycle, initial_soc, vehicle=vehicle, n_u1=n_u1, n_u2=n_u2, tol=tol)
        return cls(tuning.equivalence_factor, n_u1, n_u2), tuning


class AdaptiveECMSController(_ECMSBase):
    """Adaptive ECMS: ``s(t) = s0 + k_p (soc_ref - soc) + k_i * integral(soc_ref - soc) dt``.

    Uses no knowledge of the cycle: only the SoC feedback. ``s`` is clipped to ``[s_min, s_max]`` and
    the integral is frozen while clipped (anti-windup).

    Args:
        s0: base equivalence factor (default 2.6, about the battery-to-fuel price of series charging).
        k_p: proportional gain per unit SoC error (default 30).
        k_i: integral gain per unit SoC error per second (default 0.02).
        soc_ref: SoC to sustain; None (default) = the SoC at the start of the drive.
        s_min, s_max: bounds of ``s``.
        n_u1, n_u2: candidate grid.

    Example:
        >>> ctrl = AdaptiveECMSController()
        >>> ctrl.name, ctrl.k_p
        ('aecms', 30.0)
    """

    name = "aecms"

    def __init__(self, s0: float = 2.6, k_p: float = 30.0, k_i: float = 0.02, soc_ref: float | None = None,
                 s_min: float = 0.5, s_max: float = 8.0, n_u1: int = DEFAULT_N_U1, n_u2: int = DEFAULT_N_U2) -> None:
        for field_name, v in (("s0", s0), ("k_p", k_p), ("k_i", k_i), ("s_min", s_min), ("s_max", s_max)):
            number(f"AdaptiveECMSController.{field_name}", v, low=0)
        if not s_min < s_max:
            raise ValueError(f"AdaptiveECMSController: s_min ({s_min}) must be below s_max ({s_max}).")
        if soc_ref is not None:
            number("AdaptiveECMSController.soc_ref", soc_ref, low=0, high=1, low_open=True, high_open=True,
                   hint="or None (the battery window's middle)")
        super().__init__(n_u1, n_u2)
        self.s0, self.k_p, self.k_i = float(s0), float(k_p), float(k_i)
        self.soc_ref = soc_ref
        self.s_min, self.s_max = float(s_min), float(s_max)
        self._ref = np.zeros(0)
        self._integral = np.zeros(0)
        self._s = np.zeros(0)

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        super().reset(n, cycle, vehicle)
        self._ref = np.full(n, np.nan)
        self._integral = np.zeros(n)
        self._s = np.zeros(n)
        self._dt = vehicle.dt_s

    def _factor(self, obs: ControllerInput, i: int) -> float:
        if math.isnan(self._ref[i]):
            self._ref[i] = obs.soc[i] if self.soc_ref is None else self.soc_ref
        err = self._ref[i] - obs.soc[i]
        s = self.s0 + self.k_p * err + self.k_i * self._integral[i]
        clipped = min(self.s_max, max(self.s_min, s))
        if clipped == s:
            self._integral[i] += err * self._dt
        self._s[i] = clipped
        return clipped


@dataclass(frozen=True)
class ECMSTuning:
    """The outcome of :func:`tune_equivalence_factor`.

    Attributes:
        equivalence_factor: the tuned ``s``.
        soc_end: end SoC of the validating :func:`simulate` run with that ``s``.
        soc_initial: the initial SoC it was tuned for.
        charge_sustaining: ``|soc_end - soc_initial| <= tol``.
        iterations: bisection iterations used.
        bracket: the final ``(s_low, s_high)`` bracket.
        result: the validating simulation.
    """

    equivalence_factor: float
    soc_end: float
    soc_initial: float
    charge_sustaining: bool
    tol: float
    iterations: int
    bracket: tuple[float, float]
    result: SimResult


def _table_soc_end(tables: dict[str, np.ndarray], lhv: float, s: float, soc0: float, start_g: float = 0.0) -> float:
    """End SoC of constant-s ECMS predicted from the step tables (exact away from the SoC window edges),
    following the engine state for the start charge as the controller does."""
    cost = tables["fuel_g"] + (s / lhv) * tables["p_batt_internal_w"] + CLAMP_TIE_BREAK_G_PER_S * tables["clamped"]
    cost = np.where(tables["feasible"], cost, np.inf)
    if start_g == 0.0:
        j = np.argmin(cost, axis=1)
        return float(soc0 + tables["dsoc"][np.arange(j.size), j].sum())
    on = tables["engine_on"]
    started = cost + (start_g / START_HOLD_S) * on
    held = np.where(on, cost, np.inf)
    was_on = False
    on_s = 0.0
    total = 0.0
    for k in range(cost.shape[0]):
        row = cost[k] if was_on else started[k]
        if 0.0 < on_s < START_HOLD_S and np.isfinite(held[k].min()):
            row = held[k]
        j = int(np.argmin(row))
        was_on = bool(on[k, j])
        on_s = on_s + 1.0 if was_on else 0.0
        total += tables["dsoc"][k, j]
    return float(soc0 + total)


def tune_equivalence_factor(cycle: Any, initial_soc: float, vehicle: Vehicle | None = None,
                            n_u1: int = DEFAULT_N_U1, n_u2: int = DEFAULT_N_U2, tol: float = CHARGE_SUSTAIN_TOL,
                            s_bounds: tuple[float, float] = (0.5, 10.0), max_iter: int = 60) -> ECMSTuning:
    """Bisect the constant equivalence factor until ECMS is charge-sustaining on ``cycle``.

    The end SoC is non-decreasing in ``s`` (a dearer battery is used less). Each bisection step predicts
    the end SoC from per-step candidate tables (one batched kernel call per step, computed once; exact
    while the drive stays clear of the SoC window edges), stopping when ``|soc_end - soc_initial| <= tol``
    or the bracket collapses; the result is then validated by a full :func:`simulate` run, and if the
    validation disagrees the bisection continues on simulated runs.

    Raises:
        ValueError: ``initial_soc`` outside the battery window, ``tol`` <= 0, or a bad bracket.
    """
    veh = vehicle if vehicle is not None else load_vehicle()
    bat = veh.battery
    if not bat.soc_min < initial_soc < bat.soc_max:
        raise ValueError(f"initial_soc {initial_soc!r} lies outside the SoC window [{bat.soc_min}, {bat.soc_max}].")
    if not tol > 0:
        raise ValueError(f"tol must be > 0 (SoC units, e.g. 0.005), got {tol!r}.")
    lo, hi = float(s_bounds[0]), float(s_bounds[1])
    if not 0 < lo < hi:
        raise ValueError(f"s_bounds must satisfy 0 < low < high, got {s_bounds!r}.")
    cyc = _cycles.load(cycle)
    sim = Simulator(veh)
    tables = candidate_tables(sim, cyc, *action_grid(n_u1, n_u2))
    lhv = veh.engine.fuel_lhv_j_per_g

    def run(s: float) -> SimResult:
        return simulate(ECMSController(s, n_u1, n_u2), cyc, initial_soc, simulator=sim)

    def bisect(err_of, lo: float, hi: float, iters: int) -> tuple[float, float, float, int]:
        best_s, best_err = lo, err_of(lo)
        if best_err >= 0:          # even the cheapest battery price charges: take the low end
            return lo, lo, hi, 0
        e_hi = err_of(hi)
        if e_hi <= 0:
            return hi, lo, hi, 0
        if abs(e_hi) < abs(best_err):
            best_s, best_err = hi, e_hi
        it = 0
        for it in range(1, iters + 1):
            mid = 0.5 * (lo + hi)
            e = err_of(mid)
            if abs(e) < abs(best_err):
                best_s, best_err = mid, e
            if abs(e) <= tol:
                return mid, lo, hi, it
            if e < 0:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-9:
                break
        return best_s, lo, hi, it

    start_g = veh.engine.start_fuel_g
    s, b_lo, b_hi, iters = bisect(lambda s: _table_soc_end(tables, lhv, s, initial_soc, start_g) - initial_soc,
                                  lo, hi, max_iter)
    res = run(s)
    soc_end = res.summary["soc_end"]
    if abs(soc_end - initial_soc) > tol:
        # The tables disagree (the drive touched a window edge): bisect on simulated drives instead.
        cache: dict[float, SimResult] = {}

        def sim_err(x: float) -> float:
            cache[x] = run(x)
            return cache[x].summary["soc_end"] - initial_soc

        s, b_lo, b_hi, more = bisect(sim_err, lo, hi, 30)
        iters += more
        res = cache[s] if s in cache else run(s)
        soc_end = res.summary["soc_end"]
    return ECMSTuning(float(s), float(soc_end), float(initial_soc), bool(abs(soc_end - initial_soc) <= tol),
                      float(tol), int(iters), (float(b_lo), float(b_hi)), res)
