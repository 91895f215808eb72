"""Drive a cycle with a controller, for one vehicle or a batch, and summarise it.

A controller is any callable ``controller(obs) -> (u_mg1, u_mg2)`` where ``obs`` is a
:class:`ControllerInput` (arrays of shape (N,)) and the two commands are arrays of shape (N,) in
[-1, 1]. An optional ``controller.reset(n_vehicles, cycle, vehicle)`` is called before the first step.

Example:
    >>> from phev_marl.sim import simulate, ThermostatController
    >>> res = simulate(ThermostatController(), "udds", initial_soc=0.3)
    >>> sorted(k for k in res.summary if k.startswith("fuel"))[:2]
    ['fuel_corrected_l_per_100km', 'fuel_g']
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from phev_marl.sim import kernel as _k
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.params import Vehicle

Controller = Callable[["ControllerInput"], tuple[np.ndarray, np.ndarray]]

ENERGY_SINKS = ("p_wheel_w", "loss_eng_w", "loss_mg1_w", "loss_mg2_w", "loss_batt_w", "p_brake_w", "p_aux_w")
ENERGY_SOURCES = ("p_fuel_w", "p_batt_internal_w")

INTERVENTION_TOL_W = 1.0
"""A clamped step is an *intervention* when a limit moved the commanded point by more than this
(``clamp_change_w``), else an *adjustment* (round-off-sized top-ups, ~1e-9 W). docs/metrics.md."""
_EVENT_BITS = _k.B_MAP | _k.B_OVERSPEED     # map-range and over-speed events are counted apart


@dataclass
class ControllerInput:
    """What a controller sees before step ``k``: the demand of the step to come and the state.

    Arrays have shape (N,) and are updated in place every step (copy them to keep them).
    """

    step: int
    time_s: float
    t_dem_nm: np.ndarray
    p_dem_w: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    soc: np.ndarray
    progress: float
    vehicle: Vehicle
    last: StepOutput | None = None


@dataclass
class SimResult:
    """Time series and summaries of a simulated drive.

    Attributes:
        trace: field name -> array (T, N) (or (T,) for a single vehicle) of every kernel output,
            plus ``u_mg1`` / ``u_mg2`` (the commands as given) and ``soc_start`` (SoC before each step).
        summary: a dict for a single vehicle, a list of dicts for a batch (see :func:`summarize`).
        time_s: start time of each step, shape (T,).
    """

    trace: dict[str, np.ndarray]
    summary: Any
    time_s: np.ndarray
    cycle_name: str
    distance_km: float
    n_vehicles: int
    single: bool = field(default=False)


class ConstantController:
    """Always the same commands (a trivial controller for tests and the CLI)."""

    def __init__(self, u_mg1: float = 0.0, u_mg2: float = 1.0) -> None:
        self.u_mg1, self.u_mg2 = float(u_mg1), float(u_mg2)
        self._u1 = self._u2 = np.zeros(0)

    def reset(self, n: int, cycle, vehicle) -> None:
        self._u1 = np.full(n, self.u_mg1)
        self._u2 = np.full(n, self.u_mg2)

    def __call__(self, obs: ControllerInput):
        if self._u1.size != obs.soc.size:
            self.reset(obs.soc.size, None, obs.vehicle)
        return self._u1, self._u2


class ThermostatController:
    """A simple charge-sustaining rule: MG2 drives, the engine generates in series below a SoC band.

    The engine turns on (``u_mg1 = u_gen``) when SoC falls below ``soc_on`` and off above ``soc_off``.
    MG2 covers the demand (``u_mg2 = 1``); the simulator adds the engine in parallel only when MG2 is
    saturated. This is the CLI's demonstration controller, not the paper's rule-based baseline.
    """

    def __init__(self, soc_on: float = 0.27, soc_off: float = 0.31, u_gen: float = 0.35) -> None:
        if not soc_on < soc_off:
            raise ValueError(f"soc_on ({soc_on}) must be below soc_off ({soc_off}).")
        self.soc_on, self.soc_off, self.u_gen = soc_on, soc_off, u_gen
        self._on = np.zeros(0, dtype=bool)

    def reset(self, n: int, cycle, vehicle) -> None:
        self._on = np.zeros(n, dtype=bool)
        self._u1 = np.zeros(n)
        self._u2 = np.ones(n)

    def __call__(self, obs: ControllerInput):
        if self._on.size != obs.soc.size:
            self.reset(obs.soc.size, None, obs.vehicle)
        self._on |= obs.soc < self.soc_on
        self._on &= ~(obs.soc > self.soc_off)
        np.multiply(self._on, self.u_gen, out=self._u1)
        return self._u1, self._u2


def energy_residual_w(fields: dict[str, np.ndarray]) -> np.ndarray:
    """Per-step energy balance: fuel + battery internal power - (wheel + every loss + brake + aux)."""
    src = sum(fields[k] for k in ENERGY_SOURCES)
    return src - sum(fields[k] for k in ENERGY_SINKS)


def sequential_sum(x: np.ndarray) -> np.ndarray:
    """Sum over steps (axis 0) in step order: the same float result for a batch, a single run or an env
    that accumulates ``total += value`` every step (numpy's pairwise ``sum`` would differ by round-off)."""
    return np.cumsum(x, axis=0)[-1]


def summarize(trace: dict[str, np.ndarray], initial_soc: np.ndarray, distance_km: float, vehicle: Vehicle,
              dt_s: float) -> list[dict[str, float]]:
    """Summaries per vehicle from a trace of (T, N) arrays. Definitions: docs/metrics.md."""
    from phev_marl.sim.metrics import corrected_fuel_g, fuel_l_per_100km

    fuel_g = sequential_sum(trace["fuel_rate_g_per_s"] * dt_s)     # the map's fuel (the env's info["fuel_g"])
    soc_end = trace["soc"][-1]
    resid = energy_residual_w(trace)
    flags = trace["clamp_flags"].astype(np.int64)
    mode = trace["mode"]
    on = mode >= 1
    starts = on[0].astype(np.int64) + np.sum(on[1:] & ~on[:-1], axis=0)
    start_fuel_g = starts * vehicle.engine.start_fuel_g      # one charge per start (docs/model.md)
    total_g = fuel_g + start_fuel_g
    clamped = (flags & ~_EVENT_BITS) != 0
    big = trace["clamp_change_w"] > INTERVENTION_TOL_W
    out = []
    eta = vehicle.charge_equivalent_efficiency
    for i in range(soc_end.size):
        corr = corrected_fuel_g(fuel_g[i], initial_soc[i], soc_end[i], vehicle, eta)
        corr_total = corrected_fuel_g(total_g[i], initial_soc[i], soc_end[i], vehicle, eta)
        s = {
            "fuel_g": float(fuel_g[i]),
            "distance_km": float(distance_km),
            "fuel_l_per_100km": fuel_l_per_100km(fuel_g[i], distance_km, vehicle),
            "fuel_corrected_g": float(corr),
            "fuel_corrected_l_per_100km": fuel_l_per_100km(corr, distance_km, vehicle),
            "soc_initial": float(initial_soc[i]),
            "soc_end": float(soc_end[i]),
            "soc_error_pct": float(abs(soc_end[i] - initial_soc[i]) / initial_soc[i] * 100.0),
            "energy_residual_j": float(sequential_sum(resid[:, i]) * dt_s),
            "energy_residual_max_w": float(np.max(np.abs(resid[:, i]))),
            "clamp_count": int(np.count_nonzero(flags[:, i] & ~_k.B_MAP)),
            "intervention_steps": int(np.count_nonzero(clamped[:, i] & big[:, i])),
            "adjustment_steps": int(np.count_nonzero(clamped[:, i] & ~big[:, i])),
            "map_range_count": int(np.count_nonzero(flags[:, i] & _k.B_MAP)),
            "over_speed_steps": int(np.count_nonzero(flags[:, i] & _k.B_OVERSPEED)),
            "shortfall_steps": int(np.count_nonzero(trace["shortfall_nm"][:, i] > 1e-6)),
            "shortfall_energy_j": float(sequential_sum(np.maximum(trace["p_dem_w"][:, i] - trace["p_wheel_w"][:, i],
                                                                  0.0) * dt_s)),
            "engine_starts": int(starts[i]),
            "engine_starts_per_km": float(starts[i] / distance_km) if distance_km > 0 else float("nan"),
            "engine_start_fuel_g": float(start_fuel_g[i]),
            # With the engine starts' fuel: what the controllers are ranked on (docs/metrics.md).
            "fuel_total_g": float(total_g[i]),
            "fuel_total_l_per_100km": fuel_l_per_100km(total_g[i], distance_km, vehicle),
            "fuel_total_corrected_g": float(corr_total),
            "fuel_total_corrected_l_per_100km": fuel_l_per_100km(corr_total, distance_km, vehicle),
            "mode_share_ev": float(np.mean(mode[:, i] == _k.MODE_EV)),
            "mode_share_series": float(np.mean(mode[:, i] == _k.MODE_SERIES)),
            "mode_share_parallel": float(np.mean(mode[:, i] == _k.MODE_PARALLEL)),
            "loss_total_j": float(sequential_sum(trace["p_loss_w"][:, i] * dt_s)),
            "charge_equivalent_efficiency": float(eta),
        }
        for bit_name, bit in _k.CLAMP_BITS.items():
            s[f"clamp_{bit_name}"] = int(np.count_nonzero(flags[:, i] & bit))
        out.append(s)
    return out


def simulate(controller: Controller, cycle, initial_soc, vehicle: Vehicle | None = None,
             simulator: Simulator | None = None) -> SimResult:
    """Drive ``cycle`` with ``controller`` from ``initial_soc`` (a float, or an array of N vehicles).

    Args:
        controller: callable ``(ControllerInput) -> (u_mg1, u_mg2)``, arrays of shape (N,).
        cycle: a :class:`~phev_marl.cycles.DriveCycle`, a shipped cycle name or a CSV path.
        initial_soc: float (one vehicle; the summary is a dict) or array of N values (a list of dicts).
        vehicle: the vehicle; the reference car if None (ignored when ``simulator`` is given).
        simulator: reuse a built :class:`Simulator` (avoids rebuilding the kernel parameters).
    """
    from phev_marl import cycles as _cycles

    cyc = _cycles.load(cycle)
    sim = simulator if simulator is not None else Simulator(vehicle)
    veh = sim.vehicle
    if abs(cyc.dt_s - veh.dt_s) > 1e-12:
        raise ValueError(f"cycle step {cyc.dt_s} s differs from the vehicle's dt_s {veh.dt_s} s.")
    single = np.ndim(initial_soc) == 0
    soc0 = np.atleast_1d(np.asarray(initial_soc, dtype=np.float64)).copy()
    if soc0.ndim != 1 or soc0.size == 0:
        raise ValueError(f"initial_soc must be a float or a 1-D array, got shape {np.shape(initial_soc)}.")
    bat = veh.battery
    bad = (soc0 < bat.soc_min) | (soc0 > bat.soc_max) | ~np.isfinite(soc0)
    if np.any(bad):
        raise ValueError(
            f"initial_soc {soc0[bad][:3]} lies outside the SoC window [{bat.soc_min}, {bat.soc_max}]; "
            "pick a value inside it or change the vehicle's battery.soc_min/soc_max."
        )
    n = soc0.size
    steps = cyc.n_steps
    t_dem, p_dem = sim.wheel_demand(cyc.step_speed_mps, cyc.accel_mps2)
    trace_buf = np.empty((steps, n, _k.N_FIELDS))  # the output buffer's memory order: a plain copy per step
    u1_log = np.empty((steps, n))
    u2_log = np.empty((steps, n))
    soc_log = np.empty((steps, n))
    soc = soc0.copy()
    out = StepOutput(n)
    v_k = np.empty(1)
    a_k = np.empty(1)
    obs = ControllerInput(0, 0.0, np.empty(n), np.empty(n), np.empty(n), np.empty(n), soc, 0.0, veh)
    if hasattr(controller, "reset"):
        controller.reset(n, cyc, veh)
    for k in range(steps):
        obs.step = k
        obs.time_s = float(cyc.time_s[k])
        obs.progress = k / steps
        obs.t_dem_nm.fill(t_dem[k])
        obs.p_dem_w.fill(p_dem[k])
        obs.speed_mps.fill(cyc.step_speed_mps[k])
        obs.accel_mps2.fill(cyc.accel_mps2[k])
        u1, u2 = controller(obs)
        u1 = np.broadcast_to(np.asarray(u1, dtype=np.float64), (n,))
        u2 = np.broadcast_to(np.asarray(u2, dtype=np.float64), (n,))
        if not (_k.all_finite(np.ascontiguousarray(u1)) and _k.all_finite(np.ascontiguousarray(u2))):
            raise ValueError(f"controller {controller!r} returned NaN or inf at step {k} (t = {obs.time_s} s).")
        u1_log[k] = u1
        u2_log[k] = u2
        soc_log[k] = soc
        v_k[0] = cyc.step_speed_mps[k]
        a_k[0] = cyc.accel_mps2[k]
        sim.step(v_k, a_k, u1_log[k], u2_log[k], soc, out, check=False)
        trace_buf[k] = out.buffer.T
        soc[:] = out.buffer[_k.F_SOC]
        obs.last = out
    trace = {name: trace_buf[:, :, j] for j, name in enumerate(_k.FIELDS)}
    trace["u_mg1"] = u1_log
    trace["u_mg2"] = u2_log
    trace["soc_start"] = soc_log
    summary = summarize(trace, soc0, cyc.distance_km, veh, veh.dt_s)
    if single:
        trace = {key: val[:, 0] for key, val in trace.items()}
    return SimResult(trace, summary[0] if single else summary, np.asarray(cyc.time_s[:-1]), cyc.name,
                     cyc.distance_km, n, single)
