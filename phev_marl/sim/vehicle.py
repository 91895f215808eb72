"""Build a :class:`~phev_marl.sim.params.Vehicle` from a TOML vehicle file and the shipped maps.

The component maps are scaled to the vehicle's ratings (docs/model.md, "Component scaling"):

* torque axes x ``torque_scale = rated_torque / map_max_torque``;
* speed axes x ``speed_scale = (rated_power / map_max_power) / torque_scale``;
* engine fuel rate x ``torque_scale * speed_scale`` (BSFC preserved); machine losses likewise
  (efficiency preserved).

Example:
    >>> from phev_marl.sim import load_vehicle
    >>> veh = load_vehicle("immd_phev")
    >>> round(veh.engine.max_torque.y.max())
    175
"""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path

import numpy as np

from phev_marl._data import data_root
from phev_marl.sim.params import (
    RPM_PER_RAD_PER_S,
    BatteryParams,
    BodyParams,
    Curve1D,
    DrivelineParams,
    EngineParams,
    MachineParams,
    Map2D,
    Vehicle,
)

_SECTIONS = ("body", "driveline", "engine", "mg1", "mg2", "battery")


def available_vehicles() -> list[str]:
    """Names of the shipped vehicle files."""
    return sorted(p.stem for p in (data_root() / "vehicles").glob("*.toml"))


def _read_grid(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grid CSV: first row torques, first column speeds; empty cell = outside the envelope (NaN)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    cols = np.array([float(c) for c in rows[0][1:]])
    speeds, z = [], []
    for line_no, row in enumerate(rows[1:], start=2):
        try:
            speeds.append(float(row[0]))
            z.append([float(c) if c.strip() else math.nan for c in row[1:]])
        except ValueError as exc:
            raise ValueError(f"{path}: line {line_no}: non-numeric map value ({exc}).") from None
    return np.array(speeds), cols, np.array(z)


def _read_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    return data[:, 0], data[:, 1]


def _scales(rpm: np.ndarray, tmax: np.ndarray, rated_power_w: float, rated_torque_nm: float):
    map_power_w = float(np.max(rpm / RPM_PER_RAD_PER_S * tmax))
    torque_scale = rated_torque_nm / float(np.max(tmax))
    speed_scale = (rated_power_w / map_power_w) / torque_scale
    return torque_scale, speed_scale, map_power_w


def _engine(sec: dict, root: Path, mg1: MachineParams, mg1_ratio: float, prov: dict) -> EngineParams:
    rpm, torque, fuel = _read_grid(root / sec["fuel_map"])
    c_rpm, c_tmax = _read_curve(root / sec["max_torque_curve"])
    rated_p, rated_t = sec["rated_power_kw"] * 1e3, sec["rated_torque_nm"]
    ts, ss, map_p = _scales(c_rpm, c_tmax, rated_p, rated_t)
    # A zero-torque column by linear (Willans-line) extrapolation of the first two: fuel at zero load.
    f0 = fuel[:, 0] - (fuel[:, 1] - fuel[:, 0]) / (torque[1] - torque[0]) * torque[0]
    fuel = np.column_stack([np.maximum(f0, 0.0), fuel])
    torque = np.concatenate([[0.0], torque])
    speed = rpm / RPM_PER_RAD_PER_S * ss
    fuel_map = Map2D(speed, torque * ts, fuel * ts * ss, name="engine.fuel_map")
    tmax = Curve1D(c_rpm / RPM_PER_RAD_PER_S * ss, c_tmax * ts, name="engine.max_torque")
    ool = _optimal_line(fuel_map, tmax, mg1, mg1_ratio)
    prov["engine"] = {"torque_scale": ts, "speed_scale": ss, "map_max_power_w": map_p,
                      "min_speed_rpm": float(tmax.x[0] * RPM_PER_RAD_PER_S),
                      "max_speed_rpm": float(tmax.x[-1] * RPM_PER_RAD_PER_S)}
    return EngineParams(fuel_map, tmax, ool, float(sec["fuel_lhv_j_per_g"]), float(sec["fuel_density_kg_per_l"]))


def _optimal_line(fuel_map: Map2D, tmax: Curve1D, mg1: MachineParams, mg1_ratio: float) -> Curve1D:
    """Least-fuel engine speed for each mechanical power, inside the engine and MG1 torque limits."""
    from phev_marl.sim.kernel import interp2_many

    speeds = np.linspace(tmax.x[0], tmax.x[-1], 800)
    t_cap = np.minimum(np.interp(speeds, tmax.x, tmax.y),
                       mg1_ratio * np.interp(mg1_ratio * speeds, mg1.max_torque.x, mg1.max_torque.y))
    p_max = float(np.max(speeds * t_cap))
    powers = np.linspace(0.0, p_max, 401)
    best = np.empty_like(powers)
    fuel = np.empty_like(speeds)
    for k, p in enumerate(powers):
        torque = p / speeds
        interp2_many(fuel_map.x, fuel_map.y, fuel_map.z, speeds, torque, fuel)
        fuel[torque > t_cap * (1 - 1e-9)] = np.inf
        best[k] = speeds[int(np.argmin(fuel))]
    best = np.maximum.accumulate(best)  # a monotone line: no speed jumps between neighbouring powers
    return Curve1D(powers, best, name="engine.optimal_line")


def _machine(name: str, sec: dict, root: Path, prov: dict) -> MachineParams:
    rpm, torque, eta = _read_grid(root / sec["loss_source"])
    c_rpm, c_tmax = _read_curve(root / sec["max_torque_curve"])
    rated_p, rated_t = sec["rated_power_kw"] * 1e3, sec["rated_torque_nm"]
    ts, ss, map_p = _scales(c_rpm, c_tmax, rated_p, rated_t)
    # Outside the envelope (empty cells) hold the row's last valid efficiency: those points are never
    # operated (the torque limit is lower) but the bilinear cell next to the limit reads them.
    for r in range(eta.shape[0]):
        valid = np.flatnonzero(np.isfinite(eta[r]))
        last = eta[r, valid[-1]] if valid.size else 0.9
        eta[r, ~np.isfinite(eta[r])] = last
    w = rpm / RPM_PER_RAD_PER_S
    with np.errstate(divide="ignore", invalid="ignore"):
        loss = (w[:, None] * torque[None, :]) * (1.0 / eta - 1.0)
    # Loss at zero torque (no-load) and zero speed (stall) are extrapolated from the two neighbouring
    # lines: the source rows/columns there are placeholders (efficiency 0 or 0.1 where P_mech = 0).
    loss[:, 0] = 2 * loss[:, 1] - loss[:, 2]
    loss[0, :] = 2 * loss[1, :] - loss[2, :]
    loss = np.maximum(loss, 0.0)
    loss_map = Map2D(w * ss, torque * ts, loss * ts * ss, name=f"{name}.loss_map")
    tmax = Curve1D(c_rpm / RPM_PER_RAD_PER_S * ss, c_tmax * ts, name=f"{name}.max_torque")
    prov[name] = {"torque_scale": ts, "speed_scale": ss, "map_max_power_w": map_p,
                  "max_speed_rpm": float(tmax.x[-1] * RPM_PER_RAD_PER_S)}
    return MachineParams(name, loss_map, tmax, rated_p)


def load_vehicle(name_or_path: str | Path | None = None) -> Vehicle:
    """Load a vehicle by shipped name (default ``"immd_phev"``) or from a TOML file path.

    Raises:
        ValueError: unknown name, missing section or key, or any invalid parameter (the field is named).
    """
    root = data_root()
    if name_or_path is None:
        name_or_path = "immd_phev"
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = root / "vehicles" / f"{name_or_path}.toml"
        if not path.exists():
            raise ValueError(
                f"unknown vehicle {name_or_path!r}; available: {available_vehicles()} or a path to a .toml file."
            )
    if not path.exists():
        raise ValueError(f"vehicle file {path} does not exist.")
    with open(path, "rb") as fh:
        try:
            spec = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc}).") from None
    for sec in _SECTIONS:
        if sec not in spec:
            raise ValueError(f"{path}: missing section [{sec}]; see envs/vehicles/immd_phev.toml for the layout.")
    maps_root = path.parent.parent if (path.parent.parent / "components").exists() else root
    prov: dict = {"file": str(path)}
    try:
        body = BodyParams(**spec["body"])
        driveline = DrivelineParams(**spec["driveline"])
        mg1 = _machine("mg1", spec["mg1"], maps_root, prov)
        mg2 = _machine("mg2", spec["mg2"], maps_root, prov)
        engine = _engine(spec["engine"], maps_root, mg1, driveline.mg1_to_engine_ratio, prov)
        bat = dict(spec["battery"])
        for key in ("max_discharge_power_kw", "max_charge_power_kw"):
            if key in bat:
                bat[key.replace("_kw", "_w")] = bat.pop(key) * 1e3
        battery = BatteryParams(**bat)
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}; check the key names against envs/vehicles/immd_phev.toml.") from None
    except KeyError as exc:
        raise ValueError(f"{path}: missing key {exc}; see envs/vehicles/immd_phev.toml.") from None
    return Vehicle(spec.get("name", path.stem), body, driveline, engine, mg1, mg2, battery, provenance=prov)
