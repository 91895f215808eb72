"""Frozen, validated parameter sets of the multi-mode PHEV (SI units inside).

Every dataclass validates itself when built; a bad value raises ``ValueError`` naming the field.
Maps are stored on their (scaled) native grids with speeds in rad/s, torques in N m, powers in W.

Example:
    >>> from phev_marl.sim import load_vehicle
    >>> veh = load_vehicle()
    >>> round(veh.battery.energy_kwh, 2)
    19.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from phev_marl._validate import number
from phev_marl.sim.kernel import best_charge_efficiency, braking_soc_table

GRAVITY_MPS2 = 9.80665
RPM_PER_RAD_PER_S = 60.0 / (2.0 * math.pi)


def _positive(owner: str, name: str, value: float) -> None:
    number(f"{owner}.{name}", value, low=0, low_open=True)


def _non_negative(owner: str, name: str, value: float) -> None:
    number(f"{owner}.{name}", value, low=0)


def _frozen_array(owner: str, name: str, values: np.ndarray, ndim: int) -> np.ndarray:
    arr = np.array(values, dtype=np.float64, copy=True)
    if arr.ndim != ndim:
        raise ValueError(f"{owner}.{name} must be {ndim}-D, got shape {arr.shape}.")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} contains NaN or inf; fill or trim the map before building it.")
    arr.setflags(write=False)
    return arr


def _axis(owner: str, name: str, values: np.ndarray) -> np.ndarray:
    arr = _frozen_array(owner, name, values, 1)
    if arr.size < 2 or not np.all(np.diff(arr) > 0):
        raise ValueError(
            f"{owner}.{name} must be strictly increasing with at least 2 points "
            f"(a monotonic map axis), got {arr[:6]}..."
        )
    return arr


@dataclass(frozen=True)
class Curve1D:
    """A piecewise-linear curve y(x) on a strictly increasing axis."""

    x: np.ndarray
    y: np.ndarray
    name: str = "curve"

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", _axis(self.name, "x", self.x))
        object.__setattr__(self, "y", _frozen_array(self.name, "y", self.y, 1))
        if self.y.shape != self.x.shape:
            raise ValueError(f"{self.name}.y has shape {self.y.shape}, expected {self.x.shape} (same as x).")


@dataclass(frozen=True)
class Map2D:
    """A bilinear map z(x, y) with z of shape (len(x), len(y))."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    name: str = "map"

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", _axis(self.name, "x", self.x))
        object.__setattr__(self, "y", _axis(self.name, "y", self.y))
        object.__setattr__(self, "z", _frozen_array(self.name, "z", self.z, 2))
        if self.z.shape != (self.x.size, self.y.size):
            raise ValueError(
                f"{self.name}.z has shape {self.z.shape}, expected {(self.x.size, self.y.size)} (len(x), len(y))."
            )


@dataclass(frozen=True)
class BodyParams:
    """Vehicle body and road load (paper eq. 1-3, or the EPA coast-down form)."""

    mass_kg: float
    wheel_radius_m: float
    rotating_mass_factor: float = 0.0
    road_load_model: Literal["coastdown", "physical"] = "coastdown"
    coastdown_a_n: float = 0.0
    coastdown_b_n_per_mps: float = 0.0
    coastdown_c_n_per_mps2: float = 0.0
    rolling_resistance_coeff: float = 0.0
    drag_area_m2: float = 0.0
    air_density_kg_per_m3: float = 1.2
    grade_rad: float = 0.0

    def __post_init__(self) -> None:
        _positive("body", "mass_kg", self.mass_kg)
        _positive("body", "wheel_radius_m", self.wheel_radius_m)
        for name in ("rotating_mass_factor", "coastdown_a_n", "coastdown_b_n_per_mps", "coastdown_c_n_per_mps2",
                     "rolling_resistance_coeff", "drag_area_m2", "air_density_kg_per_m3"):
            _non_negative("body", name, getattr(self, name))
        if self.road_load_model not in ("coastdown", "physical"):
            raise ValueError(f"body.road_load_model must be 'coastdown' or 'physical', got {self.road_load_model!r}.")
        if not (isinstance(self.grade_rad, (int, float)) and abs(self.grade_rad) < 0.5):
            raise ValueError(f"body.grade_rad must be a number with |grade| < 0.5 rad, got {self.grade_rad!r}.")

    @property
    def effective_mass_kg(self) -> float:
        return self.mass_kg * (1.0 + self.rotating_mass_factor)

    @property
    def road_load_coefficients(self) -> tuple[float, float, float]:
        """(F0 [N], F1 [N/(m/s)], F2 [N/(m/s)^2]) of the road load at constant speed, grade included."""
        slope_n = self.mass_kg * GRAVITY_MPS2 * math.sin(self.grade_rad)
        if self.road_load_model == "coastdown":
            return (self.coastdown_a_n + slope_n, self.coastdown_b_n_per_mps, self.coastdown_c_n_per_mps2)
        rolling_n = self.mass_kg * GRAVITY_MPS2 * self.rolling_resistance_coeff * math.cos(self.grade_rad)
        return (rolling_n + slope_n, 0.0, 0.5 * self.air_density_kg_per_m3 * self.drag_area_m2)


@dataclass(frozen=True)
class DrivelineParams:
    """Fixed ratios: engine->wheel through the clutch (i1), MG2->wheel (i2), MG1 speed / engine speed,
    and the car's specified top speed, which the ratios must allow (checked by :class:`Vehicle`)."""

    engine_to_wheel_ratio: float
    mg2_to_wheel_ratio: float
    mg1_to_engine_ratio: float
    top_speed_mps: float

    def __post_init__(self) -> None:
        for name in ("engine_to_wheel_ratio", "mg2_to_wheel_ratio", "mg1_to_engine_ratio", "top_speed_mps"):
            _positive("driveline", name, getattr(self, name))


@dataclass(frozen=True)
class EngineParams:
    """Engine: fuel-rate map (g/s over rad/s x N m), wide-open-throttle curve, speed window, OOL.

    ``optimal_line`` maps mechanical power [W] to the speed [rad/s] of least fuel rate for that power,
    within the engine torque limit and MG1's torque limit (series mode runs on it).
    ``start_fuel_g`` is the fuel one engine start costs on top of the map (cranking enrichment and the
    run-up), charged per start by :func:`phev_marl.sim.summarize` (docs/model.md, "Engine starts").
    """

    fuel_map: Map2D
    max_torque: Curve1D
    optimal_line: Curve1D
    fuel_lhv_j_per_g: float
    fuel_density_kg_per_l: float
    start_fuel_g: float

    def __post_init__(self) -> None:
        _positive("engine", "fuel_lhv_j_per_g", self.fuel_lhv_j_per_g)
        _positive("engine", "fuel_density_kg_per_l", self.fuel_density_kg_per_l)
        _non_negative("engine", "start_fuel_g", self.start_fuel_g)
        if np.any(self.fuel_map.z < 0):
            raise ValueError("engine.fuel_map has negative fuel rates.")
        if np.any(self.max_torque.y <= 0):
            raise ValueError("engine.max_torque must be positive over its whole speed axis.")

    @property
    def min_speed_rad_per_s(self) -> float:
        return float(self.max_torque.x[0])

    @property
    def max_speed_rad_per_s(self) -> float:
        return float(self.max_torque.x[-1])

    @property
    def max_series_power_w(self) -> float:
        return float(self.optimal_line.x[-1])


@dataclass(frozen=True)
class EngineThermalParams:
    """Lumped engine temperature: warm-up, cool-down and the extra friction of a cold engine.

    One thermal mass (block, oil and coolant together) at one temperature ``T``. While the engine runs,
    ``block_heat_fraction`` of its loss (fuel power less brake work) heats the mass; the rest leaves
    with the exhaust. The mass loses ``conductance_w_per_k * (T - T_ambient)`` to the ambient, and the
    thermostat holds ``T`` at ``operating_temp_c``: what would heat it beyond goes to the radiator.
    A cold engine's friction is ``friction_multiplier(T)`` times the warm one: 1 at and above
    ``operating_temp_c``, ``cold_friction_multiplier`` at ``cold_reference_temp_c``, linear in between
    and below. The extra friction costs ``(multiplier - 1)`` times the map's zero-load fuel rate at the
    engine's speed (the Willans intercept: the fuel that overcomes friction and pumping). The defaults
    and their sources: docs/model.md, "Engine temperature".

    Example:
        >>> from phev_marl.sim import load_vehicle
        >>> th = load_vehicle().engine_thermal
        >>> [round(float(th.friction_multiplier(t)), 6) for t in (25.0, 57.5, 90.0)]
        [1.8, 1.4, 1.0]
    """

    heat_capacity_j_per_k: float = 150e3
    conductance_w_per_k: float = 12.0
    block_heat_fraction: float = 0.4
    operating_temp_c: float = 90.0
    cold_friction_multiplier: float = 1.8
    cold_reference_temp_c: float = 25.0

    def __post_init__(self) -> None:
        _positive("engine_thermal", "heat_capacity_j_per_k", self.heat_capacity_j_per_k)
        _non_negative("engine_thermal", "conductance_w_per_k", self.conductance_w_per_k)
        if not 0.0 <= self.block_heat_fraction <= 1.0:
            raise ValueError(f"engine_thermal.block_heat_fraction must lie in [0, 1], got {self.block_heat_fraction}.")
        if not self.cold_friction_multiplier >= 1.0:
            raise ValueError("engine_thermal.cold_friction_multiplier must be >= 1 (a cold engine has at least "
                             f"the warm friction), got {self.cold_friction_multiplier}.")
        if not self.cold_reference_temp_c < self.operating_temp_c:
            raise ValueError(f"engine_thermal.cold_reference_temp_c ({self.cold_reference_temp_c}) must lie below "
                             f"operating_temp_c ({self.operating_temp_c}).")
        for name in ("operating_temp_c", "cold_reference_temp_c"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"engine_thermal.{name} must be finite, got {getattr(self, name)}.")

    @property
    def friction_slope_per_k(self) -> float:
        """Rise of the friction multiplier per kelvin below the operating temperature [1/K]."""
        return (self.cold_friction_multiplier - 1.0) / (self.operating_temp_c - self.cold_reference_temp_c)

    def friction_multiplier(self, temp_c):
        """The cold engine's friction over the warm one's at ``temp_c`` (float or array), >= 1."""
        return 1.0 + self.friction_slope_per_k * np.maximum(self.operating_temp_c - np.asarray(temp_c), 0.0)


@dataclass(frozen=True)
class MachineParams:
    """An electric machine with inverter: torque-dependent loss map [W] over (rad/s, |N m|), a spin-loss
    model and a max-torque curve.

    The loss is ``L(w, T) = loss_map(|w|, |T|) + spin_loss_w(w)``: the map holds the torque-dependent part
    (zero at zero torque), the no-load (spin) loss is the documented model

        spin_loss_w(w) = P_ref * ((1 - q) |w| / w_ref + q (w / w_ref)^2)

    (iron hysteresis and bearing friction grow with speed, eddy currents and windage about with its
    square; ``P_ref = spin_loss_at_ref_speed_w`` at ``w_ref = spin_loss_ref_speed_rad_per_s``,
    ``q = spin_loss_quadratic_fraction``; docs/model.md, "Machine losses"). Losses are symmetric in
    torque sign (motoring and generating), the standard quasi-static assumption; electric power =
    mechanical output power + loss.
    """

    name: str
    loss_map: Map2D
    max_torque: Curve1D
    rated_power_w: float
    spin_loss_at_ref_speed_w: float
    spin_loss_ref_speed_rad_per_s: float
    spin_loss_quadratic_fraction: float

    def __post_init__(self) -> None:
        _positive(self.name, "rated_power_w", self.rated_power_w)
        _non_negative(self.name, "spin_loss_at_ref_speed_w", self.spin_loss_at_ref_speed_w)
        _positive(self.name, "spin_loss_ref_speed_rad_per_s", self.spin_loss_ref_speed_rad_per_s)
        q = self.spin_loss_quadratic_fraction
        if not (isinstance(q, (int, float)) and 0.0 <= q <= 1.0):
            raise ValueError(f"{self.name}.spin_loss_quadratic_fraction must lie in [0, 1], got {q!r}.")
        if np.any(self.loss_map.z < 0):
            raise ValueError(f"{self.name}.loss_map has negative losses.")
        if np.any(self.max_torque.y < 0):
            raise ValueError(f"{self.name}.max_torque must be >= 0.")

    @staticmethod
    def spin_model(p_ref_w: float, w_ref_rad_per_s: float, quadratic_fraction: float, speed_rad_per_s):
        """The spin-loss model [W] at ``speed_rad_per_s`` (numpy-broadcast); one formula for the loader,
        the kernel's coefficients and the tests."""
        x = np.abs(np.asarray(speed_rad_per_s, dtype=np.float64)) / w_ref_rad_per_s
        return p_ref_w * ((1.0 - quadratic_fraction) * x + quadratic_fraction * x * x)

    @property
    def spin_loss_coefficients(self) -> tuple[float, float]:
        """(c1 [W per rad/s], c2 [W per (rad/s)^2]) with spin loss = c1 |w| + c2 w^2."""
        p, w, q = self.spin_loss_at_ref_speed_w, self.spin_loss_ref_speed_rad_per_s, self.spin_loss_quadratic_fraction
        return p * (1.0 - q) / w, p * q / (w * w)

    def spin_loss_w(self, speed_rad_per_s):
        """No-load (zero-torque) loss [W] at a speed (rad/s)."""
        return self.spin_model(self.spin_loss_at_ref_speed_w, self.spin_loss_ref_speed_rad_per_s,
                               self.spin_loss_quadratic_fraction, speed_rad_per_s)

    @property
    def max_speed_rad_per_s(self) -> float:
        return float(self.max_torque.x[-1])


@dataclass(frozen=True)
class BatteryParams:
    """Rint battery (paper eq. 10) with a usable SoC window and power caps.

    The open-circuit voltage is the constant ``open_circuit_voltage_v`` (the paper's 350 V), or, with
    ``open_circuit_voltage_curve`` (pack OCV [V] over SoC, piecewise linear), that curve read at the SoC
    at the start of each step; ``open_circuit_voltage_v`` is then the curve's mean over SoC 0-1 (the
    nominal voltage: ``energy_kwh`` = capacity x it).
    """

    open_circuit_voltage_v: float
    internal_resistance_ohm: float
    capacity_ah: float
    soc_min: float
    soc_max: float
    max_discharge_power_w: float
    max_charge_power_w: float
    aux_power_w: float = 0.0
    open_circuit_voltage_curve: Curve1D | None = None

    def __post_init__(self) -> None:
        c = self.open_circuit_voltage_curve
        if c is not None:
            if not isinstance(c, Curve1D):
                raise ValueError(f"battery.open_circuit_voltage_curve must be a Curve1D or None, got {type(c).__name__}.")
            if c.x[0] > 0.0 or c.x[-1] < 1.0 or np.any(c.y <= 0):
                raise ValueError("battery.open_circuit_voltage_curve must cover SoC 0..1 with positive voltages, got "
                                 f"SoC {c.x[0]}..{c.x[-1]}, V {c.y.min():.1f}..{c.y.max():.1f}.")
            mean = self.ocv_integral_v(0.0, 1.0)
            if not math.isclose(self.open_circuit_voltage_v, mean, rel_tol=1e-9):
                raise ValueError(f"battery.open_circuit_voltage_v ({self.open_circuit_voltage_v!r}) must be the "
                                 f"curve's mean over SoC 0-1 ({mean:.6f} V) when open_circuit_voltage_curve is given.")
        for name in ("open_circuit_voltage_v", "internal_resistance_ohm", "capacity_ah",
                     "max_discharge_power_w", "max_charge_power_w"):
            _positive("battery", name, getattr(self, name))
        _non_negative("battery", "aux_power_w", self.aux_power_w)
        if not (0.0 < self.soc_min < self.soc_max < 1.0):
            raise ValueError(
                f"battery SoC window must satisfy 0 < soc_min < soc_max < 1, got soc_min={self.soc_min!r}, "
                f"soc_max={self.soc_max!r}."
            )
        if self.max_discharge_power_w >= 0.999 * self.rint_max_power_w:
            raise ValueError(
                f"battery.max_discharge_power_w ({self.max_discharge_power_w:.0f} W) must be below the Rint "
                f"limit U^2/(4R) = {self.rint_max_power_w:.0f} W."
            )

    def check_soc(self, name: str, soc: Any) -> np.ndarray:
        """The one rule for a SoC a user gives (an initial SoC, a SoC target, a validation SoC):
        finite and inside the window ``[soc_min, soc_max]``. Returns it as a float64 array (a
        scalar gives shape ``()``); raises ValueError naming ``name``, the window and the fix.

        Example:
            >>> from phev_marl.sim import load_vehicle
            >>> load_vehicle().battery.check_soc("initial_soc", 0.9)
            Traceback (most recent call last):
            ...
            ValueError: initial_soc=0.9 lies outside the SoC window [0.15, 0.85] of the vehicle; pick a value inside it or change the vehicle's battery.soc_min/soc_max.
        """
        if isinstance(soc, (str, bytes, bool)) or (isinstance(soc, np.ndarray) and soc.dtype.kind not in "iuf"):
            raise ValueError(f"{name} must be a number (a SoC in [{self.soc_min}, {self.soc_max}]), got {soc!r}.")
        try:
            arr = np.asarray(soc, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number (a SoC in [{self.soc_min}, {self.soc_max}]), got {soc!r}.") from None
        bad = ~np.isfinite(arr) | (arr < self.soc_min) | (arr > self.soc_max)
        if np.any(bad):
            shown = arr if arr.ndim == 0 else arr[bad][:3]
            raise ValueError(
                f"{name}={shown.tolist()!r} lies outside the SoC window [{self.soc_min}, {self.soc_max}] of the vehicle; "
                "pick a value inside it or change the vehicle's battery.soc_min/soc_max."
            )
        return arr

    @property
    def ocv_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(SoC, V) of the OCV curve the kernel reads: the curve, or two points of the constant."""
        c = self.open_circuit_voltage_curve
        if c is None:
            u = self.open_circuit_voltage_v
            return np.array([0.0, 1.0]), np.array([u, u])
        return c.x, c.y

    def ocv_v(self, soc):
        """Open-circuit voltage [V] at ``soc`` (numpy-broadcast)."""
        x, y = self.ocv_points
        return np.interp(soc, x, y)

    def ocv_integral_v(self, soc_a: float, soc_b: float) -> float:
        """Mean-value integral: (1 / (b - a)) * integral of OCV over SoC from a to b (exact for the
        piecewise-linear curve); OCV(a) when a == b."""
        if soc_a == soc_b:
            return float(self.ocv_v(soc_a))
        lo, hi = min(soc_a, soc_b), max(soc_a, soc_b)
        x, y = self.ocv_points
        inner = x[(x > lo) & (x < hi)]
        pts = np.concatenate([[lo], inner, [hi]])
        vals = np.interp(pts, x, y)
        return float(np.sum(0.5 * (vals[1:] + vals[:-1]) * np.diff(pts)) / (hi - lo))

    @property
    def rint_max_power_w(self) -> float:
        """The Rint battery's peak power U^2/(4R) at the lowest open-circuit voltage of the SoC window."""
        u = float(np.min(self.ocv_v(np.linspace(self.soc_min, self.soc_max, 2001))))
        return u**2 / (4.0 * self.internal_resistance_ohm)

    @property
    def capacity_c(self) -> float:
        return self.capacity_ah * 3600.0

    @property
    def energy_kwh(self) -> float:
        return self.capacity_ah * self.open_circuit_voltage_v / 1000.0


@dataclass(frozen=True)
class Vehicle:
    """A complete multi-mode PHEV: body, driveline, engine, MG1, MG2, battery and the engine's thermal model."""

    name: str
    body: BodyParams
    driveline: DrivelineParams
    engine: EngineParams
    mg1: MachineParams
    mg2: MachineParams
    battery: BatteryParams
    dt_s: float = 1.0
    provenance: dict = field(default_factory=dict, compare=False, repr=False)
    engine_thermal: EngineThermalParams = field(default_factory=EngineThermalParams)

    def __post_init__(self) -> None:
        _positive("vehicle", "dt_s", self.dt_s)
        for part, cls in (("body", BodyParams), ("driveline", DrivelineParams), ("engine", EngineParams),
                          ("mg1", MachineParams), ("mg2", MachineParams), ("battery", BatteryParams),
                ("engine_thermal", EngineThermalParams)):
            if not isinstance(getattr(self, part), cls):
                raise ValueError(f"vehicle.{part} must be a {cls.__name__}, got {type(getattr(self, part)).__name__}.")
        v_top = self.driveline.top_speed_mps
        if self.max_vehicle_speed_mps < v_top * (1.0 - 1e-12):
            raise ValueError(
                f"driveline.mg2_to_wheel_ratio ({self.driveline.mg2_to_wheel_ratio}) lets MG2 (max "
                f"{self.mg2.max_speed_rad_per_s * RPM_PER_RAD_PER_S:.0f} rpm) reach only "
                f"{self.max_vehicle_speed_mps * 3.6:.1f} km/h, below driveline.top_speed_mps "
                f"({v_top * 3.6:.1f} km/h); lower the ratio or the top speed."
            )

    @property
    def charge_equivalent_efficiency(self) -> float:
        """Fuel-to-battery efficiency used for SoC correction (docs/metrics.md).

        The best efficiency at which the model can turn fuel into stored charge: series charging on the
        engine's optimal line, through MG1 and the battery's internal resistance, maximised over power.
        """
        cached = self.__dict__.get("_charge_equivalent_efficiency")
        if cached is None:
            cached = best_charge_efficiency(self)
            object.__setattr__(self, "_charge_equivalent_efficiency", cached)  # derived once per vehicle
        return cached

    def braking_soc(self, speed_mps: Any) -> Any:
        """The SoC an all-electric stop from ``speed_mps`` (float or array) would return to the battery, 1.

        Interpolated in :func:`~phev_marl.sim.kernel.braking_soc_table` (the kernel brakes the car to
        a standstill at 1 m/s^2 with MG2 regenerating; derived once per vehicle). The env's
        ``braking_soc`` option adds it to the SoC that its SoC term and ``soc`` feature see, so a
        policy holds the charge that braking will bring back (docs/env.md, "Rewards").

        Example:
            >>> from phev_marl.sim import load_vehicle
            >>> round(float(load_vehicle().braking_soc(120 / 3.6)), 4)
            0.0105
        """
        table = self.__dict__.get("_braking_soc_table")
        if table is None:
            table = braking_soc_table(self)
            object.__setattr__(self, "_braking_soc_table", table)  # derived once per vehicle
        # in v^2: the gain is close to linear in the kinetic energy, so this never overshoots it
        return np.interp(np.square(speed_mps), np.square(table[0]), table[1])

    @property
    def max_vehicle_speed_mps(self) -> float:
        """The highest speed at which MG2 (geared to the wheels) stays in its speed range; at or above
        ``driveline.top_speed_mps``."""
        return float(self.mg2.max_torque.x[-1]) / self.driveline.mg2_to_wheel_ratio * self.body.wheel_radius_m
