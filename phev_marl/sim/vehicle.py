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
from phev_marl.sim.kernel import interp2_many
from phev_marl.sim.params import (
    RPM_PER_RAD_PER_S,
    BatteryParams,
    BodyParams,
    Curve1D,
    DrivelineParams,
    EngineParams,
    EngineThermalParams,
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
    fuel, n_masked = _mask_above_full_load(rpm, torque, fuel, c_rpm, c_tmax)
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
                      "max_speed_rpm": float(tmax.x[-1] * RPM_PER_RAD_PER_S),
                      "nodes_above_full_load_masked": n_masked}
    return EngineParams(fuel_map, tmax, ool, float(sec["fuel_lhv_j_per_g"]), float(sec["fuel_density_kg_per_l"]),
                        float(sec["start_fuel_g"]))


def _mask_above_full_load(rpm: np.ndarray, torque: np.ndarray, fuel: np.ndarray, c_rpm: np.ndarray,
                          c_tmax: np.ndarray) -> tuple[np.ndarray, int]:
    """Replace every fuel node above the full-load curve at its speed by the fuel rate at the BSFC of the
    highest node inside the envelope at that speed (docs/model.md, "Masking the maps").

    The source's nodes above full load are flat extrapolations with efficiencies up to 47.5 %; bilinear
    cells that straddle the full-load curve read them. With constant BSFC above the last valid node, any
    bilinear blend is a weighted harmonic mean of node efficiencies (T w is bilinear, so it interpolates
    exactly), hence never above the best node inside the envelope.
    """
    fuel = fuel.copy()
    wot = np.interp(rpm, c_rpm, c_tmax)
    n_masked = 0
    for i in range(rpm.size):
        inside = np.flatnonzero(torque <= wot[i] * (1.0 + 1e-9))
        if inside.size == 0:
            raise ValueError(f"engine fuel map: no node at or below full load at {rpm[i]:.0f} rpm.")
        j = int(inside[-1])
        above = torque > wot[i] * (1.0 + 1e-9)
        fuel[i, above] = fuel[i, j] * torque[above] / torque[j]
        n_masked += int(np.count_nonzero(above))
    return fuel, n_masked


def _optimal_line(fuel_map: Map2D, tmax: Curve1D, mg1: MachineParams, mg1_ratio: float) -> Curve1D:
    """Least-fuel engine speed for each mechanical power, inside the engine and MG1 torque limits."""
    speeds = np.linspace(tmax.x[0], tmax.x[-1], 800)
    t_cap = np.minimum(np.interp(speeds, tmax.x, tmax.y),
                       mg1_ratio * np.interp(mg1_ratio * speeds, mg1.max_torque.x, mg1.max_torque.y))
    p_max = float(np.max(speeds * t_cap))
    powers = np.linspace(0.0, p_max, 401)
    torque = powers[:, None] / speeds[None, :]  # every (power, speed) pair in one lookup
    fuel = np.empty(torque.size)
    interp2_many(fuel_map.x, fuel_map.y, fuel_map.z, np.broadcast_to(speeds, torque.shape).ravel(), torque.ravel(), fuel)
    fuel = fuel.reshape(torque.shape)
    fuel[torque > t_cap * (1 - 1e-9)] = np.inf
    best = speeds[np.argmin(fuel, axis=1)]
    best = np.maximum.accumulate(best)  # a monotone line: no speed jumps between neighbouring powers
    return Curve1D(powers, best, name="engine.optimal_line")


_SPIN_KEYS = ("spin_loss_at_ref_speed_w", "spin_loss_ref_speed_rpm", "spin_loss_quadratic_fraction")


def _machine(name: str, sec: dict, root: Path, prov: dict) -> MachineParams:
    """A machine from its efficiency map, with the map's no-load loss replaced by the documented model.

    Preprocessing, in order (docs/model.md, "Machine losses"):

    1. loss ``L = P_mech (1/eta - 1)`` at every node inside the envelope (non-empty cells); the zero-torque
       column and the zero-speed row (placeholders in the source) by linear extrapolation of the two
       neighbouring lines, as before;
    2. the split: ``L(w, T) = L(w, 0) + L_T(w, T)``, ``L_T = max(L - L(w, 0), 0)`` (torque-dependent part);
       the map's own no-load part ``L(w, 0)`` is dropped and the kernel adds the machine's spin-loss model
       ``c1 |w| + c2 w^2`` analytically (:attr:`MachineParams.spin_loss_w`), so the loss at zero torque is
       exactly that model at any speed;
    3. masking: a node outside the envelope (empty cell) holds the torque-dependent loss that gives the
       efficiency of the row's last node inside the envelope; a row wholly outside (beyond the speed
       limit) copies the last valid row's efficiencies. No node outside the envelope is more efficient
       than one inside, so no bilinear blend is either.
    """
    rpm, torque, eta = _read_grid(root / sec["loss_source"])
    c_rpm, c_tmax = _read_curve(root / sec["max_torque_curve"])
    rated_p, rated_t = sec["rated_power_kw"] * 1e3, sec["rated_torque_nm"]
    missing = [k for k in _SPIN_KEYS if k not in sec]
    if missing:
        raise KeyError(f"{name}.{missing[0]}")
    ts, ss, map_p = _scales(c_rpm, c_tmax, rated_p, rated_t)
    valid = np.isfinite(eta)
    valid[:, 0] = True                     # the extrapolated zero-torque column and zero-speed row
    valid[0, :] = np.any(valid[1:], axis=0) if valid.shape[0] > 1 else True
    w = rpm / RPM_PER_RAD_PER_S
    p_mech = w[:, None] * torque[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        loss = p_mech * (1.0 / eta - 1.0)
    # Loss at zero torque (no-load) and zero speed (stall) are extrapolated from the two neighbouring
    # lines: the source rows/columns there are placeholders (efficiency 0 or 0.1 where P_mech = 0).
    loss[:, 0] = 2 * loss[:, 1] - loss[:, 2]
    loss[0, :] = 2 * loss[1, :] - loss[2, :]
    map_no_load_w = np.maximum(loss[:, 0], 0.0) * ts * ss          # scaled, for the record
    loss_t = np.maximum(loss - loss[:, [0]], 0.0)
    loss_t[:, 0] = 0.0
    # Scale to the rated machine; the spin model is in the scaled machine's speeds.
    w_s = w * ss
    t_s = torque * ts
    loss_t = loss_t * ts * ss
    spin_ref_w = float(sec["spin_loss_at_ref_speed_w"])
    spin_ref_speed = float(sec["spin_loss_ref_speed_rpm"]) / RPM_PER_RAD_PER_S
    spin_q = float(sec["spin_loss_quadratic_fraction"])
    spin = MachineParams.spin_model(spin_ref_w, spin_ref_speed, spin_q, w_s)
    p_s = w_s[:, None] * t_s[None, :]
    n_masked = 0
    last_row = -1
    for r in range(loss_t.shape[0]):
        row_valid = np.flatnonzero(valid[r, 1:]) + 1
        if row_valid.size == 0 or r == 0:
            if r == 0:
                continue
            # Beyond the envelope in speed: the last valid row's total efficiency at every torque.
            src = last_row
            with np.errstate(divide="ignore", invalid="ignore"):
                eff = np.where(p_s[src] > 0, p_s[src] / (p_s[src] + loss_t[src] + spin[src]), 1.0)
                loss_t[r, 1:] = np.maximum(p_s[r, 1:] * (1.0 / eff[1:] - 1.0) - spin[r], 0.0)
            n_masked += loss_t.shape[1] - 1
            continue
        last_row = r
        j = int(row_valid[-1])
        beyond = ~valid[r]
        beyond[: j + 1] = False
        if np.any(beyond):
            eff_last = p_s[r, j] / (p_s[r, j] + loss_t[r, j] + spin[r])
            loss_t[r, beyond] = np.maximum(p_s[r, beyond] * (1.0 / eff_last - 1.0) - spin[r], loss_t[r, j])
            n_masked += int(np.count_nonzero(beyond))
        holes = ~valid[r]
        holes[j + 1:] = False
        if np.any(holes):                  # an empty cell inside the envelope: interpolate along torque
            loss_t[r, holes] = np.interp(t_s[holes], t_s[~holes & (np.arange(t_s.size) <= j)],
                                         loss_t[r, ~holes & (np.arange(t_s.size) <= j)])
    loss_map = Map2D(w_s, t_s, loss_t, name=f"{name}.loss_map")
    tmax = Curve1D(c_rpm / RPM_PER_RAD_PER_S * ss, c_tmax * ts, name=f"{name}.max_torque")
    prov[name] = {"torque_scale": ts, "speed_scale": ss, "map_max_power_w": map_p,
                  "max_speed_rpm": float(tmax.x[-1] * RPM_PER_RAD_PER_S), "nodes_outside_envelope_masked": n_masked,
                  "map_no_load_loss_w": {int(rpm_q): float(np.interp(rpm_q / RPM_PER_RAD_PER_S, w_s, map_no_load_w))
                                         for rpm_q in (0, 5000, 10000)}}
    return MachineParams(name, loss_map, tmax, rated_p, spin_ref_w, spin_ref_speed, spin_q)


def _ocv_curve(bat: dict, root: Path, path: Path) -> None:
    """``ocv_curve`` (a cell OCV CSV: soc, cell_ocv_v) times ``cells_in_series`` -> the pack's OCV curve;
    ``open_circuit_voltage_v`` then becomes the curve's mean over SoC 0-1 and must not be given too."""
    if "ocv_curve" not in bat:
        if "cells_in_series" in bat:
            raise ValueError(f"{path}: battery.cells_in_series is given without battery.ocv_curve.")
        return
    if "open_circuit_voltage_v" in bat:
        raise ValueError(f"{path}: battery.open_circuit_voltage_v and battery.ocv_curve are both given; the "
                         "constant OCV or the curve, not both.")
    n = bat.pop("cells_in_series", None)
    if not (isinstance(n, int) and n > 0):
        raise ValueError(f"{path}: battery.cells_in_series must be a positive integer with ocv_curve, got {n!r}.")
    soc, cell_v = _read_curve(root / bat.pop("ocv_curve"))
    curve = Curve1D(soc, cell_v * n, name="battery.open_circuit_voltage_curve")
    mean = float(np.sum(0.5 * (curve.y[1:] + curve.y[:-1]) * np.diff(curve.x)) / (curve.x[-1] - curve.x[0]))
    bat["open_circuit_voltage_curve"] = curve
    bat["open_circuit_voltage_v"] = mean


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
    text = path.read_bytes()
    try:
        spec = tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc}).") from None
    for sec in _SECTIONS:
        if sec not in spec:
            raise ValueError(f"{path}: missing section [{sec}]; see envs/vehicles/immd_phev.toml for the layout.")
    maps_root = path.parent.parent if (path.parent.parent / "components").exists() else root
    stamp = (text, _files_stamp(spec, maps_root))
    cached = _LOADED.get(str(path.resolve()))
    if cached is not None and cached[0] == stamp:  # the same file and maps as last time: the same vehicle
        return cached[1]
    vehicle = _build(spec, path, maps_root)
    _LOADED[str(path.resolve())] = (stamp, vehicle)
    return vehicle


_LOADED: dict[str, tuple[tuple, Vehicle]] = {}
"""The vehicles this process loaded, by file, with the file's text and its maps' sizes and modification
times: a vehicle is immutable (frozen dataclasses, derived tables cached on it), so a file loaded again
unchanged gives the same object, and its parsing, its optimal line and its derived tables run once."""


def _files_stamp(spec: dict, maps_root: Path) -> tuple:
    """Size and modification time of each file the spec names (its maps and curves)."""
    out = []
    for sec in spec.values():
        for value in sec.values() if isinstance(sec, dict) else ():
            if isinstance(value, str) and value.endswith(".csv"):
                f = maps_root / value
                st = f.stat() if f.is_file() else None
                out.append((str(f), st and st.st_mtime_ns, st and st.st_size))
    return tuple(out)


def _build(spec: dict, path: Path, maps_root: Path) -> Vehicle:
    """The vehicle of a parsed TOML spec (``path``: the file, for messages and provenance)."""
    prov: dict = {"file": str(path)}
    try:
        body = BodyParams(**spec["body"])
        drv = dict(spec["driveline"])
        if "top_speed_kmh" in drv:
            drv["top_speed_mps"] = drv.pop("top_speed_kmh") / 3.6
        driveline = DrivelineParams(**drv)
        mg1 = _machine("mg1", spec["mg1"], maps_root, prov)
        mg2 = _machine("mg2", spec["mg2"], maps_root, prov)
        engine = _engine(spec["engine"], maps_root, mg1, driveline.mg1_to_engine_ratio, prov)
        bat = dict(spec["battery"])
        for key in ("max_discharge_power_kw", "max_charge_power_kw"):
            if key in bat:
                bat[key.replace("_kw", "_w")] = bat.pop(key) * 1e3
        _ocv_curve(bat, maps_root, path)
        battery = BatteryParams(**bat)
        # Optional: a file without the section gets the defaults of EngineThermalParams.
        thermal = EngineThermalParams(**spec.get("engine_thermal", {}))
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}; check the key names against envs/vehicles/immd_phev.toml.") from None
    except KeyError as exc:
        raise ValueError(f"{path}: missing key {exc}; see envs/vehicles/immd_phev.toml.") from None
    return Vehicle(spec.get("name", path.stem), body, driveline, engine, mg1, mg2, battery, provenance=prov,
                   engine_thermal=thermal)
