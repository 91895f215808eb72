"""The multi-mode PHEV energy-management environment: one shared core, a PettingZoo ParallelEnv on top.

:class:`PHEVCore` holds everything the three public environments share (argument validation, the
cycle's precomputed demand, the observation table, one :class:`~phev_marl.sim.Simulator` of one
vehicle with a preallocated :class:`~phev_marl.sim.StepOutput`, rewards and info).
:class:`MultiModePHEVEnv` is the two-agent PettingZoo ParallelEnv ``multimode_phev_v0``; the
Gymnasium envs in :mod:`phev_marl.envs.gym_envs` use the same core. No physics lives here: every
step is one call of the simulator.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo.utils.env import ParallelEnv

from phev_marl import cycles as _cycles
from phev_marl.sim import kernel as _k
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import RPM_PER_RAD_PER_S, Vehicle
from phev_marl.sim.vehicle import load_vehicle

__all__ = [
    "ACCEL_REF_MPS2",
    "AGENTS",
    "DEFAULT_OBSERVATION",
    "INFO_KEYS",
    "OBSERVATION_FEATURES",
    "MultiModePHEVEnv",
    "PHEVCore",
]

AGENTS: tuple[str, str] = ("mg1", "mg2")
"""Agent names: ``mg1`` commands the generator MG1, ``mg2`` the traction motor MG2."""

OBSERVATION_FEATURES: dict[str, int] = {
    "t_dem": 1, "soc": 1, "speed": 1, "accel": 1, "prev_actions": 2, "progress": 1,
}
"""Observation feature name -> number of entries it adds."""

DEFAULT_OBSERVATION: tuple[str, ...] = ("t_dem", "soc")

SOC_OBS_SCALE: float = 0.1
"""SoC deviation from ``soc_ref`` that maps to +-1 in the ``soc`` feature (clipped beyond)."""

MG1_ON_THRESHOLD: float = 0.02
"""Smallest MG1 load fraction that turns the engine on in series mode; below it MG1 is idle."""


def sim_commands(a_mg1: float, a_mg2: float) -> tuple[float, float]:
    """The simulator's commands for the agents' actions (both in [-1, 1]).

    MG1's action is a load fraction ``g = (a_mg1 + 1) / 2`` in [0, 1]: -1 means MG1 idle (engine off
    unless the clutch closes), +1 full load (series: full generation; parallel: full MG1 load on the
    engine). Loads below :data:`MG1_ON_THRESHOLD` are idle, so a saturated actor output is truly EV
    and not an idling engine. The whole range moves the operating point (no dead half-range, which
    would give DDPG no gradient). MG2's action is passed through (eq. 21).

    Example:
        >>> sim_commands(-1.0, 1.0), sim_commands(1.0, 0.5)
        ((0.0, 1.0), (1.0, 0.5))
    """
    g = 0.5 * (a_mg1 + 1.0)
    return (g if g >= MG1_ON_THRESHOLD else 0.0), a_mg2
"""The paper's state (eq. 18): ``[T_dem, SoC]``."""

ACCEL_REF_MPS2: float = 4.0
"""Acceleration that maps to 1 in the ``accel`` feature, m/s^2 (clipped beyond)."""

INFO_KEYS: tuple[str, ...] = (
    "fuel_g", "fuel_corrected_g", "soc", "p_loss_kw", "loss_eng_kw", "loss_batt_kw", "mode", "t_dem_nm",
    "wheel_power_kw", "shortfall_nm", "eng_speed_rpm", "eng_torque_nm", "mg1_torque_nm", "mg2_torque_nm",
    "battery_power_kw", "r_global", "r_local", "action_clipped",
)
"""Keys of every ``info`` dict, at reset and at every step; every value is a Python float."""

_F = _k.FIELD_INDEX
# Rows of the step output read every step (one .tolist() of the column, then plain list indexing).
_I_T_DEM, _I_P_WHEEL, _I_SHORT, _I_MODE = _F["t_dem_nm"], _F["p_wheel_w"], _F["shortfall_nm"], _F["mode"]
_I_ENG_W, _I_ENG_T, _I_FUEL = _F["eng_speed_rad_per_s"], _F["eng_torque_nm"], _F["fuel_rate_g_per_s"]
_I_LOSS_ENG, _I_MG1_T, _I_LOSS_MG1 = _F["loss_eng_w"], _F["mg1_torque_nm"], _F["loss_mg1_w"]
_I_MG2_T, _I_LOSS_MG2, _I_P_BATT = _F["mg2_torque_nm"], _F["loss_mg2_w"], _F["p_batt_w"]
_I_LOSS_BATT, _I_SOC, _I_P_LOSS, _I_P_BRAKE = _F["loss_batt_w"], _F["soc"], _F["p_loss_w"], _F["p_brake_w"]


def _finite_number(name: str, value: Any, *, low: float | None = None, high: float | None = None,
                   low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r} ({type(value).__name__}).")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}.")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {v!r}.")
    if high is not None and v > high:
        raise ValueError(f"{name} must be <= {high}, got {v!r}.")
    return v


def _resolve_vehicle(vehicle: Vehicle | str | None, soc_window: Sequence[float] | None) -> Vehicle:
    if vehicle is None or isinstance(vehicle, str):
        veh = load_vehicle(vehicle)  # raises ValueError naming the shipped vehicles
    elif isinstance(vehicle, Vehicle):
        veh = vehicle
    else:
        raise ValueError(
            f"vehicle must be None (the reference car), a shipped vehicle name or a phev_marl.sim.Vehicle, "
            f"got {type(vehicle).__name__}."
        )
    if soc_window is None:
        return veh
    if isinstance(soc_window, (str, bytes)) or not isinstance(soc_window, Sequence) or len(soc_window) != 2:
        raise ValueError(f"soc_window must be None or a (soc_min, soc_max) pair, got {soc_window!r}.")
    lo = _finite_number("soc_window[0]", soc_window[0])
    hi = _finite_number("soc_window[1]", soc_window[1])
    try:
        battery = dataclasses.replace(veh.battery, soc_min=lo, soc_max=hi)
    except ValueError as exc:
        raise ValueError(f"soc_window={tuple(soc_window)!r} is not a valid SoC window: {exc}") from None
    return dataclasses.replace(veh, battery=battery)


def _resolve_observation(observation: Sequence[str] | None) -> tuple[str, ...]:
    if observation is None:
        return DEFAULT_OBSERVATION
    if isinstance(observation, str) or not isinstance(observation, Sequence):
        raise ValueError(
            f"observation must be a list of feature names such as ['t_dem', 'soc', 'speed'], got {observation!r}; "
            f"features: {list(OBSERVATION_FEATURES)}."
        )
    names = tuple(observation)
    if not names:
        raise ValueError(f"observation must name at least one feature out of {list(OBSERVATION_FEATURES)}.")
    for name in names:
        if name not in OBSERVATION_FEATURES:
            raise ValueError(f"unknown observation feature {name!r}; choose from {list(OBSERVATION_FEATURES)}.")
    if len(set(names)) != len(names):
        raise ValueError(f"observation lists a feature twice: {list(names)}; name each feature once.")
    return names


class PHEVCore:
    """State, observation, reward and info shared by the PettingZoo and Gymnasium envs (one vehicle).

    The envs own the seeding and the action checks; the core takes validated commands in [-1, 1].
    Arguments are those of :class:`MultiModePHEVEnv` (see there) and are validated here.

    Example:
        >>> import numpy as np
        >>> core = PHEVCore(cycle="udds")
        >>> core.reset(np.random.default_rng(0))
        >>> core.advance(0.0, 1.0)
        >>> core.k, core.soc == core.initial_soc  # the car stands still in the first second of UDDS
        (1, True)
    """

    def __init__(self, cycle: str | Any = "learning", initial_soc: float | Sequence[float] = 0.28,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 observation: Sequence[str] | None = None, alpha: float = 0.1, beta_low: float = 300.0,
                 relevance_ratio: float = 0.2, soc_ref: float | None = None,
                 reward_includes_motor_losses: bool = False, soc_shaping: float = 0.99) -> None:
        self.vehicle = _resolve_vehicle(vehicle, soc_window)
        self.soc_shaping = _finite_number("soc_shaping", soc_shaping, low=0.0, high=0.999999)
        bat = self.vehicle.battery
        self.soc_min, self.soc_max = float(bat.soc_min), float(bat.soc_max)
        self.alpha = _finite_number("alpha", alpha, low=0.0, low_open=True)
        self.beta_low = _finite_number("beta_low", beta_low, low=0.0)
        self.relevance_ratio = _finite_number("relevance_ratio", relevance_ratio, low=0.0)
        if not isinstance(reward_includes_motor_losses, (bool, np.bool_)):
            raise ValueError(
                f"reward_includes_motor_losses must be True or False, got {reward_includes_motor_losses!r}."
            )
        self.reward_includes_motor_losses = bool(reward_includes_motor_losses)
        window = f"the SoC window [{self.soc_min}, {self.soc_max}]"
        if soc_ref is None:
            self.soc_ref_fixed: float | None = None
        else:
            self.soc_ref_fixed = _finite_number("soc_ref", soc_ref)
            if not self.soc_min <= self.soc_ref_fixed <= self.soc_max:
                raise ValueError(f"soc_ref={soc_ref!r} lies outside {window}; pick a target inside it or None.")
        if isinstance(initial_soc, (str, bytes)):
            raise ValueError(f"initial_soc must be a float or a (low, high) pair, got {initial_soc!r}.")
        if isinstance(initial_soc, Sequence) or isinstance(initial_soc, np.ndarray):
            if len(initial_soc) != 2:
                raise ValueError(f"initial_soc as a range must be a (low, high) pair, got {initial_soc!r}.")
            lo = _finite_number("initial_soc[0]", initial_soc[0])
            hi = _finite_number("initial_soc[1]", initial_soc[1])
            if not lo <= hi:
                raise ValueError(f"initial_soc range {initial_soc!r} must have low <= high.")
            self.initial_soc_range: tuple[float, float] = (lo, hi)
        else:
            v = _finite_number("initial_soc", initial_soc)
            self.initial_soc_range = (v, v)
        lo, hi = self.initial_soc_range
        if lo < self.soc_min or hi > self.soc_max:
            raise ValueError(
                f"initial_soc={initial_soc!r} lies outside {window}; pick values inside it or widen soc_window."
            )
        self.observation = _resolve_observation(observation)
        self.obs_index: dict[str, int] = {}
        n = 0
        for name in self.observation:
            self.obs_index[name] = n
            n += OBSERVATION_FEATURES[name]
        self.obs_size = n
        self._i_soc = self.obs_index.get("soc", -1)
        self._i_prev = self.obs_index.get("prev_actions", -1)

        if isinstance(cycle, str) and cycle in _cycles.LEARNING_NAMES:
            self.cycle_spec: str | _cycles.DriveCycle = cycle
            self._fixed_cycle = None if cycle == "learning" else _cycles.load(cycle)
        else:
            self._fixed_cycle = _cycles.load(cycle)  # ValueError for an unknown name, a bad file or type
            self.cycle_spec = self._fixed_cycle
        if self._fixed_cycle is not None and abs(self._fixed_cycle.dt_s - self.vehicle.dt_s) > 1e-12:
            raise ValueError(
                f"cycle step {self._fixed_cycle.dt_s} s differs from the vehicle's dt_s {self.vehicle.dt_s} s."
            )

        self.sim = Simulator(self.vehicle)
        veh = self.vehicle
        d = veh.driveline
        self.t_ref_nm = float(d.mg2_to_wheel_ratio * np.max(veh.mg2.max_torque.y)
                              + d.engine_to_wheel_ratio * np.max(veh.engine.max_torque.y))
        self.v_ref_mps = float(veh.max_vehicle_speed_mps)
        self.dt_s = float(veh.dt_s)
        veh.charge_equivalent_efficiency  # derive (and cache on the vehicle) before the first step

        self.out = StepOutput(1)
        self._v, self._a = np.zeros(1), np.zeros(1)
        self._u1, self._u2, self._soc_in = np.zeros(1), np.zeros(1), np.zeros(1)
        self._cache: dict[str, tuple] = {}
        # Episode state (set by reset).
        self.cycle: _cycles.DriveCycle | None = None
        self.n_steps = 0
        self.k = 0
        self.initial_soc = self.soc = self.soc_ref = float(lo)
        self.fuel_rate_sum_g_per_s = 0.0
        self.n_clipped = 0
        self.prev_u1 = self.prev_u2 = 0.0
        self.failed = False
        self.last: list[float] | None = None
        self.r_global = self.r_local_mg1 = self.r_local_mg2 = 0.0
        self.p_loss_kw = self.loss_eng_kw = 0.0

    # -- episode ---------------------------------------------------------------------------------

    def _load_cycle(self, cyc: _cycles.DriveCycle) -> None:
        # Keyed by name: a fixed cycle has one entry, the learning cycle at most 24 (one per phase order).
        hit = self._cache.get(cyc.name)
        if hit is None:
            if abs(cyc.dt_s - self.vehicle.dt_s) > 1e-12:
                raise ValueError(f"cycle step {cyc.dt_s} s differs from the vehicle's dt_s {self.vehicle.dt_s} s.")
            speed = np.ascontiguousarray(cyc.step_speed_mps, dtype=np.float64)
            accel = np.ascontiguousarray(cyc.accel_mps2, dtype=np.float64)
            t_dem, p_dem = self.sim.wheel_demand(speed, accel)
            table = self._static_table(cyc, speed, accel, t_dem)
            hit = (cyc, speed.tolist(), accel.tolist(), t_dem, p_dem, table)
            self._cache[cyc.name] = hit
        self.cycle, self._speed, self._accel, self.t_dem_nm, self.p_dem_w, self._table = hit
        self.n_steps = cyc.n_steps

    def _static_table(self, cyc: _cycles.DriveCycle, speed: np.ndarray, accel: np.ndarray,
                      t_dem: np.ndarray) -> np.ndarray:
        """Observation rows 0..T of the cycle-only features (SoC and previous actions filled per step).

        Row ``k < T`` shows the step ``k`` about to be driven; row ``T`` (after the last step) shows a
        standstill: zero demand and acceleration, the final sample speed, progress 1.
        """
        steps = cyc.n_steps
        table = np.zeros((steps + 1, self.obs_size), dtype=np.float32)
        idx = self.obs_index
        if "t_dem" in idx:
            table[:steps, idx["t_dem"]] = np.clip(t_dem / self.t_ref_nm, -1.0, 1.0)
        if "speed" in idx:
            table[:steps, idx["speed"]] = np.clip(speed / self.v_ref_mps, -1.0, 1.0)
            table[steps, idx["speed"]] = min(1.0, float(cyc.speed_mps[-1]) / self.v_ref_mps)
        if "accel" in idx:
            table[:steps, idx["accel"]] = np.clip(accel / ACCEL_REF_MPS2, -1.0, 1.0)
        if "progress" in idx:
            table[:, idx["progress"]] = np.clip(2.0 * np.arange(steps + 1) / steps - 1.0, -1.0, 1.0)
        return table

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: draw the learning cycle's order and the initial SoC from ``rng``."""
        if self._fixed_cycle is not None:
            cyc = self._fixed_cycle
        else:
            cyc = _cycles.learning_cycle(rng)
        self._load_cycle(cyc)
        lo, hi = self.initial_soc_range
        soc0 = lo if lo == hi else float(rng.uniform(lo, hi))
        self.initial_soc = self.soc = soc0
        self.soc_ref = soc0 if self.soc_ref_fixed is None else self.soc_ref_fixed
        self.k = 0
        self.fuel_rate_sum_g_per_s = 0.0
        self.n_clipped = 0
        self.prev_u1 = self.prev_u2 = 0.0
        self.failed = False
        self.last = None
        self.r_global = self.r_local_mg1 = self.r_local_mg2 = 0.0
        self.p_loss_kw = self.loss_eng_kw = 0.0

    @property
    def done(self) -> bool:
        """True once the last step of the cycle was driven (or the state failed)."""
        return self.k >= self.n_steps or self.failed

    def advance(self, u_mg1: float, u_mg2: float) -> None:
        """Drive step ``k`` with actions already in [-1, 1] (mapped by :func:`sim_commands`); update
        SoC, fuel and the reward terms."""
        k = self.k
        self._v[0] = self._speed[k]
        self._a[0] = self._accel[k]
        self._u1[0], self._u2[0] = sim_commands(u_mg1, u_mg2)
        self._soc_in[0] = self.soc
        self.sim.step(self._v, self._a, self._u1, self._u2, self._soc_in, self.out, check=False)
        o = self.out.buffer[:, 0].tolist()
        self.last = o
        soc = o[_I_SOC]
        self.fuel_rate_sum_g_per_s += o[_I_FUEL]
        p_loss_w = o[_I_P_LOSS]
        if self.reward_includes_motor_losses:
            p_loss_w += o[_I_LOSS_MG1] + o[_I_LOSS_MG2] + o[_I_P_BRAKE]
        p_loss_kw = p_loss_w * 1e-3
        loss_eng_kw = o[_I_LOSS_ENG] * 1e-3
        alpha = self.alpha
        r_global = -alpha * p_loss_kw
        soc_ref = self.soc_ref
        # Eq. 23 and 26 (same as rewards.soc_term, inlined for the hot path), plus the potential-based
        # shaping of the SoC deficit (rewards.soc_shaping_term), which leaves optimal policies unchanged.
        deficit = soc_ref - soc if soc < soc_ref else 0.0
        self.r_local_mg1 = -self.beta_low * deficit
        g = self.soc_shaping
        if g > 0.0:
            before = self.soc
            deficit_before = soc_ref - before if before < soc_ref else 0.0
            self.r_local_mg1 += self.beta_low / (1.0 - g) * (deficit_before - g * deficit)
        self.r_local_mg2 = -alpha * loss_eng_kw
        self.r_global = r_global
        self.p_loss_kw = p_loss_kw
        self.loss_eng_kw = loss_eng_kw
        self.prev_u1 = u_mg1
        self.prev_u2 = u_mg2
        self.k = k + 1
        if math.isfinite(soc) and math.isfinite(p_loss_w):
            self.soc = soc
        else:
            self.failed = True  # never in normal operation: the simulator keeps the state finite

    # -- outputs ---------------------------------------------------------------------------------

    def observe(self) -> np.ndarray:
        """A fresh float32 observation for the step about to be driven (row ``k`` of the table)."""
        return self.observation_for(self.k, self.soc, self.soc_ref, self.prev_u1, self.prev_u2)

    def observation_for(self, k: int, soc: float, soc_ref: float, prev_u1: float = 0.0,
                        prev_u2: float = 0.0) -> np.ndarray:
        """The observation before step ``k`` of the loaded cycle for a given state (evaluation uses it
        to show a policy exactly what the env would)."""
        obs = self._table[k].copy()
        if self._i_soc >= 0:
            x = (soc - soc_ref) / SOC_OBS_SCALE
            obs[self._i_soc] = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)  # NaN only after a failure
        if self._i_prev >= 0:
            obs[self._i_prev] = prev_u1
            obs[self._i_prev + 1] = prev_u2
        return obs

    @property
    def fuel_g(self) -> float:
        """Fuel burnt since reset, g."""
        return self.fuel_rate_sum_g_per_s * self.dt_s

    def info(self, r_local: float) -> dict[str, float]:
        """The info dict (:data:`INFO_KEYS`) of the last step, zeros for step quantities at reset."""
        o = self.last
        fuel_g = self.fuel_rate_sum_g_per_s * self.dt_s
        soc = self.soc
        fuel_corr = corrected_fuel_g(fuel_g, self.initial_soc, soc, self.vehicle)
        if o is None:
            return {
                "fuel_g": 0.0, "fuel_corrected_g": 0.0, "soc": soc, "p_loss_kw": 0.0, "loss_eng_kw": 0.0,
                "loss_batt_kw": 0.0, "mode": 0.0, "t_dem_nm": 0.0, "wheel_power_kw": 0.0, "shortfall_nm": 0.0,
                "eng_speed_rpm": 0.0, "eng_torque_nm": 0.0, "mg1_torque_nm": 0.0, "mg2_torque_nm": 0.0,
                "battery_power_kw": 0.0, "r_global": 0.0, "r_local": 0.0, "action_clipped": 0.0,
            }
        return {
            "fuel_g": fuel_g,
            "fuel_corrected_g": fuel_corr,
            "soc": soc,
            "p_loss_kw": self.p_loss_kw,
            "loss_eng_kw": self.loss_eng_kw,
            "loss_batt_kw": o[_I_LOSS_BATT] * 1e-3,
            "mode": o[_I_MODE],
            "t_dem_nm": o[_I_T_DEM],
            "wheel_power_kw": o[_I_P_WHEEL] * 1e-3,
            "shortfall_nm": o[_I_SHORT],
            "eng_speed_rpm": o[_I_ENG_W] * RPM_PER_RAD_PER_S,
            "eng_torque_nm": o[_I_ENG_T],
            "mg1_torque_nm": o[_I_MG1_T],
            "mg2_torque_nm": o[_I_MG2_T],
            "battery_power_kw": o[_I_P_BATT] * 1e-3,
            "r_global": self.r_global,
            "r_local": r_local,
            "action_clipped": float(self.n_clipped),
        }

    def status_line(self) -> str:
        """One line for ``render_mode="ansi"``."""
        k = self.k
        v_kmh = (self._speed[k - 1] if k > 0 else 0.0) * 3.6
        mode = _k.MODE_NAMES[int(self.last[_I_MODE])] if self.last is not None else "-"
        return (f"t={k:5d}/{self.n_steps} s  v={v_kmh:6.1f} km/h  mode={mode:<8}  SoC={self.soc:.4f}  "
                f"fuel={self.fuel_g:8.2f} g  P_loss={self.p_loss_kw:6.2f} kW  clipped={self.n_clipped}")

    # -- action checks ---------------------------------------------------------------------------

    def command(self, who: str, value: float) -> float:
        """A finite command clipped to [-1, 1] (counted in ``action_clipped``); NaN/inf raise."""
        if not math.isfinite(value):
            raise ValueError(
                f"action for {who} is {value!r}: NaN or inf is not a valid command; actions must be finite "
                "values in [-1, 1] (check the policy output for NaNs)."
            )
        if value > 1.0:
            self.n_clipped += 1
            return 1.0
        if value < -1.0:
            self.n_clipped += 1
            return -1.0
        return value


def _as_action_array(who: str, action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Slow path of the action check: anything array-like of the right shape, else ValueError."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"action for {who} must be a numeric array of shape {shape}, got {type(action).__name__} {action!r}."
        ) from None
    if arr.shape != shape:
        raise ValueError(
            f"action for {who}: expected shape {shape}, got {arr.shape}; pass e.g. "
            f"np.zeros({shape}, dtype=np.float32) with values in [-1, 1]."
        )
    return arr


def read_action(core: PHEVCore, who: str, action: Any) -> float:
    """The command of a one-element action (shape (1,)), checked and clipped."""
    if type(action) is np.ndarray and action.shape == (1,):
        value = action.item()
    else:
        value = _as_action_array(who, action, (1,)).item()
    return core.command(who, float(value))


class MultiModePHEVEnv(ParallelEnv):
    """``multimode_phev_v0``: two agents share the energy management of a multi-mode (i-MMD) PHEV.

    The car drives a speed trace exactly (the simulator's feasibility layer closes any gap with the
    engine, the brakes or a recorded shortfall); the agents decide *how* the demand is met. ``mg1``
    commands MG1, i.e. how hard the engine is loaded (generation in series mode, load or assist in
    parallel mode); ``mg2`` commands MG2's traction torque, which also decides when the clutch closes
    (the engine joins in parallel when MG2 leaves part of the demand, eq. 20). The paper is Hua et al.
    (2023), Applied Energy 348, 121320; the model is described in docs/model.md.

    **Agents**: ``possible_agents == ["mg1", "mg2"]``; both act at every step.

    **Action space** (each agent): ``Box(-1, 1, (1,), float32)``.

    ======  =====  ====================================================================  ========
    agent   index  quantity                                                              bounds
    ======  =====  ====================================================================  ========
    mg1     0      MG1 load fraction ``g = (a + 1) / 2``: clutch open: series            [-1, 1]
                   generation of ``g * P_mg1_rated`` on the engine's optimal line
                   (``g < 0.02``: MG1 idle, EV); parallel: MG1 load ``g * T_mg1_max``
                   on the engine (:func:`sim_commands`)
    mg2     0      ``u_mg2``: MG2 torque as a fraction of its speed-dependent limit       [-1, 1]
                   (< 0 regenerates); capped at the demand by the simulator
    ======  =====  ====================================================================  ========

    Values outside [-1, 1] are clipped and counted in ``info["action_clipped"]``; NaN or inf raises
    ``ValueError`` naming the agent; a shape other than ``(1,)`` raises ``ValueError("... expected
    shape (1,), got ...")``; a missing or unknown agent key raises ``ValueError``.

    **Observation space** (each agent, identical content): ``Box(-1, 1, (n,), float32)``, the features
    named in ``observation`` in that order. The observation at step ``k`` shows the demand of step
    ``k`` (the step the actions will be applied to) and the SoC before it.

    ================  ====  ===========================  =====  ============================================
    feature           size  quantity                     unit   scaling (then clipped to [-1, 1])
    ================  ====  ===========================  =====  ============================================
    ``t_dem``         1     wheel torque demand          N m    ``T_dem / T_ref``, ``T_ref = i2 max T_mg2 +
                                                                i1 max T_eng`` (3162 N m, reference car)
    ``soc``           1     battery SoC before the step  -      ``(soc - soc_ref) / 0.1``
    ``speed``         1     step (mean) speed            m/s    ``v / v_max`` (MG2 top speed, 39.7 m/s)
    ``accel``         1     step acceleration            m/s2   ``a / 4``
    ``prev_actions``  2     last applied (clipped)       -      as is (0 at reset)
                            ``u_mg1``, ``u_mg2``
    ``progress``      1     step index k of T            -      ``2 k / T - 1``
    ================  ====  ===========================  =====  ============================================

    The default is the paper's state (eq. 18), ``["t_dem", "soc"]``. After the last step the
    observation shows a standstill (zero demand and acceleration, progress 1).

    **Rewards** (kW; eq. 24-26, :mod:`phev_marl.envs.rewards`), with ``soc`` the SoC *after* the step:

    * ``r_global = -alpha * P_loss_kW`` with ``P_loss = Loss_eng + Loss_batt`` (eq. 6; plus MG1, MG2
      and friction-brake losses when ``reward_includes_motor_losses``);
    * ``r_local_mg1 = -beta * |soc_ref - soc|``, ``beta = 0`` if ``soc >= soc_ref`` else ``beta_low``;
    * ``r_local_mg2 = -alpha * Loss_eng_kW``;
    * ``r_mg1 = R_rel * r_global + r_local_mg1``, ``r_mg2 = R_rel * r_global + r_local_mg2``;
    * SoC shaping (``soc_shaping = g > 0``, default 0.99): ``r_local_mg1`` (and the SoC term of the Gym
      envs) also gets ``g * Phi(soc') - Phi(soc)`` with ``Phi = -beta_low / (1 - g) * max(0, soc_ref -
      soc)``: potential-based shaping (Ng, Harada and Russell, 1999), which changes no optimal policy
      when ``g`` is the learner's discount but credits charging below ``soc_ref`` in the same step
      instead of over the ~100 steps the deficit term needs.

    ``alpha`` scales every power term so that they share one unit (``alpha = 1`` is the paper's literal
    ``r_global = -P_loss``). Calibration of the defaults (docs/env.md): one second of series charging
    at 50 kW stores about 6.6e-4 SoC and adds about 85 kW of engine loss. With ``gamma = 0.99`` the
    stored charge lowers a SoC deficit for about 100 discounted steps, worth ``beta_low * 0.066``; its
    cost is ``alpha * 85 = 8.5`` for the single agent and ``R_rel * 8.5 = 1.7`` for ``mg1``. Charging
    below ``soc_ref`` pays for both only when ``beta_low`` is well above 130: the default is 300.

    **Starting state**: the cycle (``"learning"``: the four phases reshuffled by the env's own
    ``np_random``), SoC ``initial_soc`` (or uniform in ``(low, high)``), ``soc_ref`` (default: the
    episode's initial SoC, a charge-sustaining target), fuel 0, previous actions 0.

    **Episode end**: after the cycle's last step every agent is *truncated* together and
    ``agents`` becomes ``[]``. Termination means a physical failure only (a non-finite state), which
    the simulator does not produce in normal operation; the SoC window is enforced by the simulator
    (engine or brakes take over), so it never terminates an episode.

    **Info** (every agent, at reset and every step, all Python floats; :data:`INFO_KEYS`):
    ``fuel_g`` (cumulative), ``fuel_corrected_g`` (corrected to the initial SoC), ``soc`` (after the
    step), ``p_loss_kw`` (the reward's P_loss), ``loss_eng_kw``, ``loss_batt_kw``, ``mode`` (0 EV,
    1 series, 2 parallel), ``t_dem_nm``, ``wheel_power_kw``, ``shortfall_nm``, ``eng_speed_rpm``,
    ``eng_torque_nm``, ``mg1_torque_nm``, ``mg2_torque_nm``, ``battery_power_kw``, ``r_global``,
    ``r_local`` (the agent's own local term) and ``action_clipped`` (values clipped this episode).
    At reset the step quantities are 0.

    Args:
        cycle: ``"learning"`` (default; reshuffled at every reset), ``"learning_fixed"`` (phases in the
            paper's order), a shipped cycle name, a CSV path or a :class:`~phev_marl.cycles.DriveCycle`.
        initial_soc: SoC at reset, a float or a ``(low, high)`` range sampled uniformly; inside the
            SoC window.
        vehicle: ``None`` (the reference car), a shipped vehicle name or a
            :class:`~phev_marl.sim.Vehicle`.
        soc_window: ``None`` (the vehicle's, 0.15-0.85 for the reference car) or ``(soc_min, soc_max)``.
        observation: feature names (see the table); default ``["t_dem", "soc"]``.
        alpha: power scaling, 1/kW (> 0), default 0.1.
        beta_low: SoC weight below ``soc_ref`` (>= 0), default 300.
        relevance_ratio: ``R_rel`` (>= 0), default 0.2 (the paper's best).
        soc_ref: SoC target inside the window; ``None`` = the episode's initial SoC.
        reward_includes_motor_losses: add MG1, MG2 and brake losses to ``P_loss``; default False (paper).
        soc_shaping: discount ``g`` of the potential-based shaping of the SoC term (0 = off, the
            paper's literal reward); default 0.99, the learners' ``gamma``.
        render_mode: ``None`` or ``"ansi"`` (``render()`` returns one status line).

    Version history:
        * v0: initial version (simulator of issue 2, rewards eq. 24-26 in kW; MG1 action as a load
          fraction; SoC observed relative to ``soc_ref``; potential-based SoC shaping).

    Example:
        >>> import numpy as np
        >>> from phev_marl.envs import multimode_phev_v0
        >>> env = multimode_phev_v0.parallel_env(cycle="udds", initial_soc=0.3)
        >>> obs, infos = env.reset(seed=0)
        >>> obs["mg1"].shape, env.agents
        ((2,), ['mg1', 'mg2'])
        >>> act = {"mg1": np.array([0.0], np.float32), "mg2": np.array([1.0], np.float32)}
        >>> obs, rewards, terminations, truncations, infos = env.step(act)
        >>> sorted(rewards), truncations["mg1"]
        (['mg1', 'mg2'], False)
    """

    metadata = {"name": "multimode_phev_v0", "render_modes": ["ansi"], "render_fps": 1, "is_parallelizable": True}

    def __init__(self, cycle: str | Any = "learning", initial_soc: float | Sequence[float] = 0.28,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 observation: Sequence[str] | None = None, alpha: float = 0.1, beta_low: float = 300.0,
                 relevance_ratio: float = 0.2, soc_ref: float | None = None,
                 reward_includes_motor_losses: bool = False, soc_shaping: float = 0.99,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}.")
        self.render_mode = render_mode
        self.core = PHEVCore(cycle=cycle, initial_soc=initial_soc, vehicle=vehicle, soc_window=soc_window,
                             observation=observation, alpha=alpha, beta_low=beta_low,
                             relevance_ratio=relevance_ratio, soc_ref=soc_ref,
                             reward_includes_motor_losses=reward_includes_motor_losses,
                             soc_shaping=soc_shaping)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        obs_space = gymnasium.spaces.Box(-1.0, 1.0, (self.core.obs_size,), np.float32)
        self.observation_spaces = {a: obs_space for a in AGENTS}
        self.action_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32) for a in AGENTS}
        self.state_space = obs_space  # the observation already is the global state
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None

    # -- PettingZoo API --------------------------------------------------------------------------

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (seeded by ``reset(seed=...)``); drives the cycle order and initial SoC."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}.") from None

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}.") from None

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, float]]]:
        """Start an episode. ``seed`` reseeds ``np_random``; ``options`` is accepted and unused."""
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self.core.reset(self.np_random)
        self.agents = list(AGENTS)
        obs = self.core.observe()
        info = self.core.info(0.0)
        return {"mg1": obs, "mg2": obs.copy()}, {"mg1": info, "mg2": dict(info)}

    def step(self, actions: dict[str, np.ndarray]):
        """Apply both agents' actions to one 1 s step of the cycle."""
        core = self.core
        if not self.agents:
            raise ValueError("step() called with no live agents (the episode has ended); call reset() first.")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{'mg1': array, 'mg2': array}}, got {type(actions).__name__}.")
        if len(actions) != 2 or "mg1" not in actions or "mg2" not in actions:
            missing = [a for a in AGENTS if a not in actions]
            unknown = [a for a in actions if a not in AGENTS]
            raise ValueError(
                f"actions must have exactly the keys {list(AGENTS)}; missing {missing}, unknown {unknown}."
            )
        u1 = read_action(core, "agent 'mg1'", actions["mg1"])
        u2 = read_action(core, "agent 'mg2'", actions["mg2"])
        core.advance(u1, u2)
        shared = core.relevance_ratio * core.r_global
        r1 = shared + core.r_local_mg1
        r2 = shared + core.r_local_mg2
        obs = core.observe()
        info1 = core.info(core.r_local_mg1)
        info2 = dict(info1)
        info2["r_local"] = core.r_local_mg2
        failed = core.failed
        end = core.k >= core.n_steps and not failed
        if failed or end:
            self.agents = []
        return ({"mg1": obs, "mg2": obs.copy()}, {"mg1": r1, "mg2": r2},
                {"mg1": failed, "mg2": failed}, {"mg1": end, "mg2": end}, {"mg1": info1, "mg2": info2})

    def state(self) -> np.ndarray:
        """The global state: the (shared) observation."""
        return self.core.observe()

    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; create the env with render_mode='ansi'.")
            return None
        return self.core.status_line()

    def close(self) -> None:
        pass
