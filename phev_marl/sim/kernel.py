"""The one physics kernel: a quasi-static 1 s step of the multi-mode PHEV, per vehicle, compiled by numba.

Every controller, environment, ECMS and DP run through :func:`step_batch`; no other module carries
physics. One vehicle is one column of the output buffer ``out`` of shape ``(N_FIELDS, N)`` (see
:func:`output_buffer` for its memory layout); the batched loop calls the same scalar function for every
column, so a batch of N equals N single runs bit for bit.

Sub-steps, in order (docs/model.md explains each):

1. ``_road_load``: wheel force from the cycle's step speed and acceleration (eq. 1-3).
2. ``_operating_point``: actions -> MG2 torque, clutch/parallel split (eq. 20), series generation on the
   engine's optimal line, machine limits, MG2 top-up, friction brakes, shortfall; engine fuel (eq. 7),
   machine losses (eq. 8-9, as loss maps), battery terminal power (eq. 10).
3. ``_limit_battery``: the battery power caps and the SoC window. A step that breaks one goes to
   ``_enforce_limit``, which moves engine generation, then the MG2 cap, with a bracketing root finder
   (``_solve_lever``) until the limit holds (the engine or the friction brakes take over).
4. ``_battery``: Rint current, internal power, ohmic loss and the next SoC.
5. ``_engine_thermal``: the engine temperature: a cold engine's friction fuel, the heat stored and
   rejected, the temperature after the step (at the operating temperature, the default, no output of
   1-4 changes).

Nothing is allocated per step: the caller passes the output buffer.

Speed (docs/model.md, "Performance", has the measurements): the maps are packed into one table so
that calls pass three arrays, not eighteen; the hot functions run without reference counting; the
lookups are inlined into ``_operating_point`` and the small sub-steps into ``_step_one``; divisions
by constants are multiplications by reciprocals computed once in :func:`kernel_params`.
"""

from __future__ import annotations

import math
import os
import sys
from collections import namedtuple

import numpy as np
from numba import njit, prange

# Output rows, in order.  Units are in the names; mode is 0 = EV, 1 = series, 2 = parallel.
FIELDS: tuple[str, ...] = (
    "t_dem_nm",               # wheel torque demanded by the cycle
    "p_dem_w",                # wheel power demanded
    "wheel_speed_rad_per_s",
    "t_wheel_nm",             # wheel torque delivered (powertrain + friction brake)
    "p_wheel_w",              # wheel power delivered
    "shortfall_nm",           # demanded minus delivered wheel torque (>= 0), 0 when the cycle is followed
    "t_brake_nm",             # friction brake torque at the wheel (<= 0)
    "p_brake_w",              # friction brake dissipation (>= 0)
    "mode",
    "clutch_closed",
    "t_gb_nm",                # eq. 20: engine-shaft torque asked of the clutch path
    "eng_speed_rad_per_s",
    "eng_torque_nm",
    "fuel_rate_g_per_s",
    "p_eng_w",                # engine mechanical power
    "p_fuel_w",               # fuel chemical power (fuel rate x LHV)
    "loss_eng_w",             # eq. 6
    "mg1_speed_rad_per_s",
    "mg1_torque_nm",          # MG1 load torque on its shaft: > 0 generating, < 0 assisting
    "p_mg1_elec_w",           # electric power drawn by MG1 (< 0 when generating)
    "loss_mg1_w",
    "mg2_speed_rad_per_s",
    "mg2_torque_nm",          # > 0 motoring, < 0 regenerating
    "p_mg2_elec_w",           # electric power drawn by MG2
    "loss_mg2_w",
    "p_aux_w",
    "p_batt_w",               # battery terminal power, > 0 discharging (eq. 10)
    "batt_current_a",
    "p_batt_internal_w",      # open-circuit voltage x current: chemical power leaving the cells
    "loss_batt_w",            # R I^2
    "soc",                    # SoC after the step
    "p_loss_w",               # the paper's P_loss = Loss_eng + Loss_batt (eq. 6)
    "u_mg1_applied",          # the MG1 command after feasibility (differs from the action if clamped)
    "mg2_cap",                # battery limiter lever c2 (1 = none; MG2 cap max(c2,0); c2 < 0 forces MG1 load)
    "clamp_flags",            # bit mask, see CLAMP_BITS
    "clamp_change_w",         # >= 0: the largest power by which one limit moved the commanded point this step
                              # (MG2, engine, MG1 or series clamp, MG2 top-up, battery limiter, shortfall)
    # Engine temperature (``_engine_thermal``): loss_eng_w = heat_exhaust_w + heat_stored_w + heat_rejected_w.
    "fuel_cold_g_per_s",      # >= 0: the cold engine's extra friction fuel, included in fuel_rate_g_per_s
    "eng_temp_c",             # engine temperature after the step [deg C]
    "heat_exhaust_w",         # the part of loss_eng_w that leaves with the exhaust
    "heat_stored_w",          # heat stored in the engine's thermal mass, C (T_end - T_start) / dt (< 0 cooling)
    "heat_rejected_w",        # heat from the engine's mass to the ambient and the radiator
)
N_FIELDS = len(FIELDS)
FIELD_INDEX = {name: k for k, name in enumerate(FIELDS)}

MODE_EV, MODE_SERIES, MODE_PARALLEL = 0, 1, 2
MODE_NAMES = ("ev", "series", "parallel")

CLAMP_BITS = {
    "mg2_torque": 1,        # MG2 torque limited by its curve
    "clutch_blocked": 2,    # parallel needed but engine speed outside its window; MG2 took over
    "engine_torque": 4,     # engine torque limited (WOT or >= 0)
    "mg1_torque": 8,        # MG1 torque limited
    "series_power": 16,     # series power request above the engine/MG1 capability
    "battery_power": 32,    # battery power cap
    "soc_window": 64,       # SoC window would have been left
    "map_range": 128,       # a map was read outside its grid (clamped to the edge)
    "shortfall": 256,       # the cycle was not followed
    "over_speed": 512,      # MG2 (geared to the wheels) beyond its maximum speed: no traction, a shortfall
}
B_MG2, B_CLUTCH, B_ENG, B_MG1, B_SERIES, B_BATT, B_SOC, B_MAP, B_SHORT, B_OVERSPEED = (
    1, 2, 4, 8, 16, 32, 64, 128, 256, 512)

# Scalar parameter vector layout: the vehicle's scalars, then quantities derived from them once.
SCALARS: tuple[str, ...] = (
    "mass_eff_kg", "wheel_radius_m", "f0_n", "f1_n_per_mps", "f2_n_per_mps2",
    "i1", "i2", "r1", "lhv_j_per_g",
    "eng_min_speed", "eng_max_speed", "series_max_power_w", "mg1_rated_power_w",
    "ocv_v", "r_ohm", "soc_min", "soc_max",
    "p_dis_max_w", "p_chg_max_w", "p_aux_w",
    # spin (no-load) loss c1 |w| + c2 w^2 of each machine [W per rad/s, W per (rad/s)^2]
    "mg1_spin_c1", "mg1_spin_c2", "mg2_spin_c1", "mg2_spin_c2",
    "ocv_varies",             # 1.0 if the OCV follows a curve over SoC, 0.0 for the constant ocv_v
    # engine temperature (EngineThermalParams)
    "eng_conductance_w_per_k", "eng_block_heat_fraction", "eng_operating_temp_c", "eng_friction_slope_per_k",
    # derived
    "current_per_soc_a",      # capacity_c / dt_s: the current that moves the SoC by 1 in one step
    "inv_i1", "inv_i2", "inv_r1", "inv_wheel_radius_per_m", "inv_2r_per_ohm",
    "soc_per_a",              # dt_s / capacity_c: the SoC one ampere moves in one step
    "eng_k_per_j",            # dt_s / heat capacity: the temperature rise of one watt for one step
    "eng_heat_capacity_per_dt",  # heat capacity / dt_s [W/K]
)

# The component maps, packed into one float array ``tab`` and located by the int array ``idx``.
# An axis of n points at offset a: tab[a] = (n - 1) / (x[n-1] - x[0]) (the uniform-grid cell guess),
# tab[a+1 : a+1+n] = x, tab[a+1+n : a+2n] = 1 / (x[j+1] - x[j]) (the cells' inverse widths).
# A curve's descriptor in idx is (a_x, n, a_y); a map's is (a_x, nx, a_y, ny, a_z) with
# z[i, j] = tab[a_z + i * ny + j].  One flat pair of arrays instead of 18 keeps every call cheap.
CURVES: tuple[str, ...] = ("eng_tmax", "ool", "mg1_tmax", "mg2_tmax", "ocv")   # ocv: pack OCV [V] over SoC
MAPS: tuple[str, ...] = ("eng_fuel", "mg1_loss", "mg2_loss")

# The indices above as compile-time constants for numba (F_T_DEM_NM = 0, ...), one line each.
# BEGIN generated by tools/gen_kernel_fields.py from FIELDS, SCALARS, CURVES, MAPS; do not edit.
# Output rows (FIELDS).
F_T_DEM_NM = 0
F_P_DEM_W = 1
F_WHEEL_SPEED_RAD_PER_S = 2
F_T_WHEEL_NM = 3
F_P_WHEEL_W = 4
F_SHORTFALL_NM = 5
F_T_BRAKE_NM = 6
F_P_BRAKE_W = 7
F_MODE = 8
F_CLUTCH_CLOSED = 9
F_T_GB_NM = 10
F_ENG_SPEED_RAD_PER_S = 11
F_ENG_TORQUE_NM = 12
F_FUEL_RATE_G_PER_S = 13
F_P_ENG_W = 14
F_P_FUEL_W = 15
F_LOSS_ENG_W = 16
F_MG1_SPEED_RAD_PER_S = 17
F_MG1_TORQUE_NM = 18
F_P_MG1_ELEC_W = 19
F_LOSS_MG1_W = 20
F_MG2_SPEED_RAD_PER_S = 21
F_MG2_TORQUE_NM = 22
F_P_MG2_ELEC_W = 23
F_LOSS_MG2_W = 24
F_P_AUX_W = 25
F_P_BATT_W = 26
F_BATT_CURRENT_A = 27
F_P_BATT_INTERNAL_W = 28
F_LOSS_BATT_W = 29
F_SOC = 30
F_P_LOSS_W = 31
F_U_MG1_APPLIED = 32
F_MG2_CAP = 33
F_CLAMP_FLAGS = 34
F_CLAMP_CHANGE_W = 35
F_FUEL_COLD_G_PER_S = 36
F_ENG_TEMP_C = 37
F_HEAT_EXHAUST_W = 38
F_HEAT_STORED_W = 39
F_HEAT_REJECTED_W = 40
# Scalar parameters (SCALARS).
S_MASS_EFF_KG = 0
S_WHEEL_RADIUS_M = 1
S_F0_N = 2
S_F1_N_PER_MPS = 3
S_F2_N_PER_MPS2 = 4
S_I1 = 5
S_I2 = 6
S_R1 = 7
S_LHV_J_PER_G = 8
S_ENG_MIN_SPEED = 9
S_ENG_MAX_SPEED = 10
S_SERIES_MAX_POWER_W = 11
S_MG1_RATED_POWER_W = 12
S_OCV_V = 13
S_R_OHM = 14
S_SOC_MIN = 15
S_SOC_MAX = 16
S_P_DIS_MAX_W = 17
S_P_CHG_MAX_W = 18
S_P_AUX_W = 19
S_MG1_SPIN_C1 = 20
S_MG1_SPIN_C2 = 21
S_MG2_SPIN_C1 = 22
S_MG2_SPIN_C2 = 23
S_OCV_VARIES = 24
S_ENG_CONDUCTANCE_W_PER_K = 25
S_ENG_BLOCK_HEAT_FRACTION = 26
S_ENG_OPERATING_TEMP_C = 27
S_ENG_FRICTION_SLOPE_PER_K = 28
S_CURRENT_PER_SOC_A = 29
S_INV_I1 = 30
S_INV_I2 = 31
S_INV_R1 = 32
S_INV_WHEEL_RADIUS_PER_M = 33
S_INV_2R_PER_OHM = 34
S_SOC_PER_A = 35
S_ENG_K_PER_J = 36
S_ENG_HEAT_CAPACITY_PER_DT = 37
# Curve descriptors in idx (CURVES), then map descriptors (MAPS).
C_ENG_TMAX = 0
C_OOL = 3
C_MG1_TMAX = 6
C_MG2_TMAX = 9
C_OCV = 12
M_ENG_FUEL = 15
M_MG1_LOSS = 20
M_MG2_LOSS = 25
# END generated

KernelParams = namedtuple("KernelParams", ["sc", "tab", "idx"])
"""What the kernel reads: ``sc`` (scalars, see SCALARS), ``tab`` and ``idx`` (the packed maps)."""

# The hot functions are compiled without numba's reference counting (``_nrt=False``): they only read
# and write the arrays they are given and never allocate, so the atomic incref/decref pairs on every
# call between them buy nothing. ``_hot_inline`` functions are inlined by numba into their callers;
# ``_operating_point``, ``_enforce_limit`` and ``_solve_lever`` stay calls (compile time). The
# measurements behind both choices: docs/model.md, "Performance", "Kernel compilation choices".
_hot = njit(cache=True, _nrt=False)
_hot_inline = njit(cache=True, _nrt=False, inline="always")

# Table offsets and the vehicle index are unsigned: numba then indexes without the negative-index
# wrap-around (docs/model.md, "Kernel compilation choices").
_U0, _U1, _U2 = np.uint64(0), np.uint64(1), np.uint64(2)

_MAX_SOLVER_ITERS = 100
_MAX_NEWTON_STEPS = 4
_LEVER_TOL = 1e-12        # the limiter's lever is resolved to this width, or
_POWER_TOL_W = 0.1        # until the battery power is within this of its limit, on the feasible side
_SOC_MARGIN = 1e-12


class _Packer:
    """Builds ``tab`` and ``idx`` (layout above) from axes, curves and maps, in call order."""

    def __init__(self) -> None:
        self.chunks: list[np.ndarray] = []
        self.size = 0
        self.idx: list[int] = []

    def _put(self, values) -> int:
        arr = np.ascontiguousarray(values, dtype=np.float64).ravel()
        self.chunks.append(arr)
        self.size += arr.size
        return self.size - arr.size

    def axis(self, x) -> int:
        x = np.asarray(x, dtype=np.float64)
        a = self._put([(x.size - 1) / (x[-1] - x[0])])
        self._put(x)
        self._put(1.0 / np.diff(x))
        return a

    def curve(self, x, y) -> None:
        self.idx += [self.axis(x), len(x), self._put(y)]

    def map(self, x, y, z) -> None:
        self.idx += [self.axis(x), len(x), self.axis(y), len(y), self._put(z)]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        tab = np.concatenate(self.chunks) if self.chunks else np.zeros(0)
        return tab, np.array(self.idx, dtype=np.uint64)

    @classmethod
    def one(cls, *arrays) -> tuple[np.ndarray, np.ndarray]:
        """(tab, idx) of one curve (x, y) or one map (x, y, z), at descriptor position 0."""
        pk = cls()
        (pk.curve if len(arrays) == 2 else pk.map)(*arrays)
        return pk.arrays()


def kernel_params(vehicle) -> KernelParams:
    """Flatten a :class:`~phev_marl.sim.params.Vehicle` into the arrays the kernel reads."""
    b, d, e, bat = vehicle.body, vehicle.driveline, vehicle.engine, vehicle.battery
    th = vehicle.engine_thermal
    f0, f1, f2 = b.road_load_coefficients
    values = {
        "mass_eff_kg": b.effective_mass_kg, "wheel_radius_m": b.wheel_radius_m,
        "f0_n": f0, "f1_n_per_mps": f1, "f2_n_per_mps2": f2,
        "i1": d.engine_to_wheel_ratio, "i2": d.mg2_to_wheel_ratio, "r1": d.mg1_to_engine_ratio,
        "lhv_j_per_g": e.fuel_lhv_j_per_g,
        "eng_min_speed": e.min_speed_rad_per_s, "eng_max_speed": e.max_speed_rad_per_s,
        "series_max_power_w": e.max_series_power_w, "mg1_rated_power_w": vehicle.mg1.rated_power_w,
        "ocv_v": bat.open_circuit_voltage_v, "r_ohm": bat.internal_resistance_ohm,
        "soc_min": bat.soc_min, "soc_max": bat.soc_max,
        "p_dis_max_w": bat.max_discharge_power_w, "p_chg_max_w": bat.max_charge_power_w,
        "p_aux_w": bat.aux_power_w,
        "mg1_spin_c1": vehicle.mg1.spin_loss_coefficients[0], "mg1_spin_c2": vehicle.mg1.spin_loss_coefficients[1],
        "mg2_spin_c1": vehicle.mg2.spin_loss_coefficients[0], "mg2_spin_c2": vehicle.mg2.spin_loss_coefficients[1],
        "ocv_varies": 0.0 if bat.open_circuit_voltage_curve is None else 1.0,
        "eng_conductance_w_per_k": th.conductance_w_per_k, "eng_block_heat_fraction": th.block_heat_fraction,
        "eng_operating_temp_c": th.operating_temp_c, "eng_friction_slope_per_k": th.friction_slope_per_k,
        "current_per_soc_a": bat.capacity_c / vehicle.dt_s,
        # Reciprocals, so that the step multiplies where it would divide.
        "inv_i1": 1.0 / d.engine_to_wheel_ratio, "inv_i2": 1.0 / d.mg2_to_wheel_ratio,
        "inv_r1": 1.0 / d.mg1_to_engine_ratio, "inv_wheel_radius_per_m": 1.0 / b.wheel_radius_m,
        "inv_2r_per_ohm": 1.0 / (2.0 * bat.internal_resistance_ohm), "soc_per_a": vehicle.dt_s / bat.capacity_c,
        "eng_k_per_j": vehicle.dt_s / th.heat_capacity_j_per_k,
        "eng_heat_capacity_per_dt": th.heat_capacity_j_per_k / vehicle.dt_s,
    }
    sc = np.array([values[name] for name in SCALARS], dtype=np.float64)
    m1, m2 = vehicle.mg1, vehicle.mg2
    pk = _Packer()
    for curve in (e.max_torque, e.optimal_line, m1.max_torque, m2.max_torque):  # order of CURVES
        pk.curve(curve.x, curve.y)
    ocv_soc, ocv_v = bat.ocv_points
    pk.curve(ocv_soc, ocv_v)
    for m in (e.fuel_map, m1.loss_map, m2.loss_map):  # order of MAPS
        pk.map(m.x, m.y, m.z)
    tab, idx = pk.arrays()
    return KernelParams(sc, tab, idx)


# --------------------------------------------------------------------------------------------- lookups
@_hot_inline
def _cell(tab, a, n, q):
    """The grid cell j (0 <= j <= n-2) of the axis at ``a`` with x[j] <= q < x[j+1] (the last cell for
    q = x[-1]).

    Starts from the uniform-grid guess and walks to the right cell: O(1) on the uniform axes of the
    machine maps, a step or two on the engine's irregular ones; the same cell as a binary search.
    """
    x = a + _U1
    g = int((q - tab[x]) * tab[a])
    j = np.uint64(min(max(g, 0), int(n) - 2))
    last = n - _U2
    while j < last and q >= tab[x + j + _U1]:
        j += _U1
    while j > _U0 and q < tab[x + j]:
        j -= _U1
    return j


@_hot_inline
def _curve(tab, idx, c, q):
    """Linear interpolation of curve ``c`` (its descriptor's position in idx); clamps outside and says so."""
    a = idx[c]
    n = idx[c + 1]
    y = idx[c + 2]
    x = a + _U1
    if q <= tab[x]:
        return tab[y], q < tab[x]
    if q >= tab[x + n - _U1]:
        return tab[y + n - _U1], q > tab[x + n - _U1]
    j = _cell(tab, a, n, q)
    t = (q - tab[x + j]) * tab[x + n + j]
    return tab[y + j] + t * (tab[y + j + _U1] - tab[y + j]), False


@_hot_inline
def _map(tab, idx, m, qx, qy):
    """Bilinear interpolation of map ``m``; clamps to the grid edge and says so."""
    ax = idx[m]
    nx = idx[m + 1]
    ay = idx[m + 2]
    ny = idx[m + 3]
    z = idx[m + 4]
    x = ax + _U1
    y = ay + _U1
    out = False
    if qx < tab[x]:
        qx, out = tab[x], True
    elif qx > tab[x + nx - _U1]:
        qx, out = tab[x + nx - _U1], True
    if qy < tab[y]:
        qy, out = tab[y], True
    elif qy > tab[y + ny - _U1]:
        qy, out = tab[y + ny - _U1], True
    i = _cell(tab, ax, nx, qx)
    j = _cell(tab, ay, ny, qy)
    tx = (qx - tab[x + i]) * tab[x + nx + i]
    ty = (qy - tab[y + j]) * tab[y + ny + j]
    if qx == tab[x + nx - _U1]:
        tx = 1.0              # the last node (or a query clamped to it) exactly: 1/width rounds
    if qy == tab[y + ny - _U1]:
        ty = 1.0
    k = z + i * ny + j
    k1 = k + ny
    z0 = tab[k] + ty * (tab[k + _U1] - tab[k])
    z1 = tab[k1] + ty * (tab[k1 + _U1] - tab[k1])
    return z0 + tx * (z1 - z0), out


@_hot
def _map_many(tab, idx, qx, qy, result):
    for k in range(qx.size):
        result[k] = _map(tab, idx, 0, qx[k], qy[k])[0]


def interp1(x, y, q) -> tuple[float, bool]:
    """Linear interpolation on a strictly increasing axis, by the kernel's own lookup; clamps outside
    and says so (the flag is True when ``q`` lies outside the axis).

    A Python helper for checks and tools: it packs a table on every call (microseconds); the kernel
    reads the tables :func:`kernel_params` packed once."""
    tab, idx = _Packer.one(x, y)
    value, outside = _curve(tab, idx, 0, float(q))
    return value, outside


def interp2(x, y, z, qx, qy) -> tuple[float, bool]:
    """Bilinear interpolation of z[len(x), len(y)] by the kernel's own lookup; clamps to the grid edge
    and says so."""
    tab, idx = _Packer.one(x, y, z)
    value, outside = _map(tab, idx, 0, float(qx), float(qy))
    return value, outside


def interp2_many(x, y, z, qx, qy, result) -> None:
    """:func:`interp2` at every (qx[k], qy[k]), written to ``result``."""
    tab, idx = _Packer.one(x, y, z)
    _map_many(tab, idx, np.ascontiguousarray(qx, dtype=np.float64), np.ascontiguousarray(qy, dtype=np.float64),
              result)


@_hot_inline
def _machine_tmax(tab, idx, c, speed):
    """Torque limit at |speed|; zero beyond the machine's maximum speed."""
    s = abs(speed)
    n = idx[c + 1]
    if s > tab[idx[c] + n]:
        return 0.0, True
    return _curve(tab, idx, c, s)[0], False


@_hot_inline
def _machine_loss(sc, tab, idx, m, s_c1, speed, torque):
    """Machine loss [W]: the torque-dependent map plus the spin-loss model c1 |w| + c2 w^2 (coefficients
    at sc[s_c1], sc[s_c1 + 1]); zero at standstill without torque."""
    if speed == 0.0 and torque == 0.0:
        return 0.0, False
    s = abs(speed)
    loss, outside = _map(tab, idx, m, s, abs(torque))
    return loss + s * (sc[s_c1] + sc[s_c1 + 1] * s), outside


# ------------------------------------------------------------------------------------------- sub-steps
@_hot_inline
def _road_load(sc, speed_mps, accel_mps2):
    """Wheel force [N] (eq. 1); a stopped vehicle (step speed 0) feels no road load."""
    inertial = sc[S_MASS_EFF_KG] * accel_mps2
    if speed_mps <= 0.0:
        return inertial
    return sc[S_F0_N] + sc[S_F1_N_PER_MPS] * speed_mps + sc[S_F2_N_PER_MPS2] * speed_mps * speed_mps + inertial


@_hot
def wheel_demand(sc, speed_mps, accel_mps2, t_dem_nm, p_dem_w):
    """Demanded wheel torque and power for arrays of step speeds and accelerations."""
    for k in range(speed_mps.size):
        f = _road_load(sc, speed_mps[k], accel_mps2[k])
        t_dem_nm[k] = f * sc[S_WHEEL_RADIUS_M]
        p_dem_w[k] = f * speed_mps[k]


@_hot
def _operating_point(sc, tab, idx, t_dem, w_wheel, u1, u2, c2, out, i):
    """Map the two commands to a feasible operating point; write it to column i; return P_batt [W]."""
    i1 = sc[S_I1]
    i2 = sc[S_I2]
    r1 = sc[S_R1]
    flags = 0

    # MG2 (traction): u2 is a fraction of the speed-dependent torque limit (eq. 21).
    w2 = i2 * w_wheel
    t2max, overspeed = _machine_tmax(tab, idx, C_MG2_TMAX, w2)
    if overspeed:
        # The car is asked to go faster than MG2, always geared to the wheels, may spin: the powertrain
        # gives no traction (MG2 torque 0, the clutch stays open) and the demand becomes a shortfall.
        flags |= B_OVERSPEED
    # c2 in [-1, 1] is the battery limiter's lever (1 = no limit): MG2 may use max(c2, 0) of its torque
    # limit, and MG1's load on the engine must be at least -c2 of its limit (c2 < 0 forces generation).
    t2lim = max(c2, 0.0) * t2max
    t_brake = 0.0
    shaft = 0.0          # torque passed through the closed clutch, engine-shaft side
    t_gb = 0.0
    w_e = 0.0
    t_eng = 0.0
    t1e = 0.0            # MG1 load referred to the engine shaft
    mode = MODE_EV
    clutch = 0.0
    # ``covered``: MG2 alone delivers the demand. Then nothing is left for the clutch or the friction
    # brakes, whatever i2 * (t_dem / i2) rounds to (a round-off remainder would otherwise close the
    # clutch and run the engine for 1e-14 N m, or brake with a positive 1e-14 N m).
    covered = False
    chg = 0.0            # the largest power one limit moved the commanded point by (clamp_change_w)
    if t_dem <= 0.0:
        # Braking or standing: MG2 regenerates up to its limit, friction brakes take the rest.
        t2 = t_dem * sc[S_INV_I2]
        covered = True
        if t2 < -t2lim:
            t2 = -t2lim
            covered = False
        t_gb_wheel = 0.0
    else:
        t2 = u2 * t2max
        if t2 >= t_dem * sc[S_INV_I2]:
            t2 = t_dem * sc[S_INV_I2]         # MG2 alone covers the demand: never deliver more than asked
            covered = True
        if t2 > t2lim:
            chg = max(chg, (t2 - t2lim) * w2)
            t2 = t2lim
            flags |= B_MG2
            covered = False
        elif t2 < -t2lim:
            chg = max(chg, (-t2lim - t2) * w2)
            t2 = -t2lim
            flags |= B_MG2
        t_gb_wheel = 0.0 if covered else t_dem - i2 * t2

    if t_gb_wheel > 0.0:
        # Eq. 20: what MG2 leaves of the demand must come through the clutch (parallel mode).
        w_clutch = i1 * w_wheel
        deficit = t_gb_wheel
        if overspeed:
            pass
        elif w_clutch >= sc[S_ENG_MIN_SPEED] and w_clutch <= sc[S_ENG_MAX_SPEED]:
            mode = MODE_PARALLEL
            clutch = 1.0
            w_e = w_clutch
            t_gb = t_gb_wheel * sc[S_INV_I1]
            temax = _curve(tab, idx, C_ENG_TMAX, w_e)[0]
            t1m, beyond = _machine_tmax(tab, idx, C_MG1_TMAX, r1 * w_e)
            t1m_e = r1 * t1m
            # The engine serves the clutch demand plus MG1's commanded load, within [0, WOT]; MG1 then
            # takes what keeps the shaft at T_GB (assisting if the engine is short), within its limit.
            t_eng = t_gb + u1 * t1m_e
            if t_eng > temax:
                chg = max(chg, (t_eng - temax) * w_e)
                t_eng = temax
                flags |= B_ENG
            elif t_eng < 0.0:
                t_eng = 0.0
            t1e = t_eng - t_gb
            load_min = -min(c2, 1.0) * t1m_e
            if t1e < load_min:
                chg = max(chg, (load_min - t1e) * w_e)
                t1e = load_min
                t_eng = max(0.0, min(temax, t_gb + t1e))
                flags |= B_MG1
            shaft = t_eng - t1e
            deficit = t_gb_wheel - i1 * shaft
        else:
            flags |= B_CLUTCH
        if deficit > 1e-12 * max(1.0, t_dem):
            # MG2 tops up what the engine path could not give.
            t2_new = min(t2 + deficit * sc[S_INV_I2], t2lim)
            if t2_new > t2:
                chg = max(chg, (t2_new - t2) * w2)
                t2 = t2_new
                flags |= B_MG2
            if t_dem - (i2 * t2 + i1 * shaft) > 1e-9 * max(1.0, t_dem):
                chg = max(chg, (t_dem - (i2 * t2 + i1 * shaft)) * w_wheel)
                flags |= B_SHORT
    else:
        t_brake = 0.0 if covered else t_dem - i2 * t2     # < 0: the friction brakes take the rest

    if mode != MODE_PARALLEL and u1 > 0.0:
        # Series: MG1 generates u1 x its rated power; the engine runs on its optimal line.
        p_gen = u1 * sc[S_MG1_RATED_POWER_W]
        if p_gen > sc[S_SERIES_MAX_POWER_W]:
            chg = max(chg, p_gen - sc[S_SERIES_MAX_POWER_W])
            p_gen = sc[S_SERIES_MAX_POWER_W]
            flags |= B_SERIES
        w_e = _curve(tab, idx, C_OOL, p_gen)[0]
        t1m, beyond = _machine_tmax(tab, idx, C_MG1_TMAX, r1 * w_e)
        tcap = min(_curve(tab, idx, C_ENG_TMAX, w_e)[0], r1 * t1m)
        t_eng = p_gen / w_e
        if t_eng > tcap:
            chg = max(chg, (t_eng - tcap) * w_e)
            t_eng = tcap
            flags |= B_SERIES
        t1e = t_eng
        mode = MODE_SERIES

    # Engine (eq. 6-7).
    if mode != MODE_EV:
        fuel, outside = _map(tab, idx, M_ENG_FUEL, w_e, t_eng)
        if outside:
            flags |= B_MAP
    else:
        fuel = 0.0
    p_eng = t_eng * w_e
    p_fuel = fuel * sc[S_LHV_J_PER_G]

    # MG1 and MG2 (eq. 8-9 as symmetric loss maps): electric = mechanical output + loss.
    w1 = r1 * w_e
    t1 = t1e * sc[S_INV_R1]
    loss1, outside = _machine_loss(sc, tab, idx, M_MG1_LOSS, S_MG1_SPIN_C1, w1, t1)
    if outside:
        flags |= B_MAP
    p1e = -t1 * w1 + loss1
    loss2, outside = _machine_loss(sc, tab, idx, M_MG2_LOSS, S_MG2_SPIN_C1, w2, t2)
    if outside:
        flags |= B_MAP
    p2e = t2 * w2 + loss2
    p_batt = p1e + p2e + sc[S_P_AUX_W]

    t_wheel = i2 * t2 + i1 * shaft + t_brake
    out[F_T_DEM_NM, i] = t_dem
    out[F_P_DEM_W, i] = t_dem * w_wheel
    out[F_WHEEL_SPEED_RAD_PER_S, i] = w_wheel
    out[F_T_WHEEL_NM, i] = t_wheel
    out[F_P_WHEEL_W, i] = t_wheel * w_wheel
    out[F_SHORTFALL_NM, i] = max(0.0, t_dem - t_wheel)
    out[F_T_BRAKE_NM, i] = t_brake
    out[F_P_BRAKE_W, i] = -t_brake * w_wheel
    out[F_MODE, i] = mode
    out[F_CLUTCH_CLOSED, i] = clutch
    out[F_T_GB_NM, i] = t_gb
    out[F_ENG_SPEED_RAD_PER_S, i] = w_e
    out[F_ENG_TORQUE_NM, i] = t_eng
    out[F_FUEL_RATE_G_PER_S, i] = fuel
    out[F_P_ENG_W, i] = p_eng
    out[F_P_FUEL_W, i] = p_fuel
    out[F_LOSS_ENG_W, i] = p_fuel - p_eng
    out[F_MG1_SPEED_RAD_PER_S, i] = w1
    out[F_MG1_TORQUE_NM, i] = t1
    out[F_P_MG1_ELEC_W, i] = p1e
    out[F_LOSS_MG1_W, i] = loss1
    out[F_MG2_SPEED_RAD_PER_S, i] = w2
    out[F_MG2_TORQUE_NM, i] = t2
    out[F_P_MG2_ELEC_W, i] = p2e
    out[F_LOSS_MG2_W, i] = loss2
    out[F_P_AUX_W, i] = sc[S_P_AUX_W]
    out[F_P_BATT_W, i] = p_batt
    out[F_U_MG1_APPLIED, i] = u1
    out[F_MG2_CAP, i] = c2
    out[F_CLAMP_FLAGS, i] = flags
    out[F_CLAMP_CHANGE_W, i] = chg
    return p_batt


@_hot_inline
def _rint_power(sc, ocv, current_a):
    """Terminal power [W] of the Rint battery at a current (> 0 discharging) and open-circuit voltage."""
    return ocv * current_a - sc[S_R_OHM] * current_a * current_a


@_hot_inline
def _power_limits(sc, ocv, soc):
    """(max discharge, max charge) terminal power [W], from the caps and the SoC window, and whether the
    SoC window (not the cap) binds each."""
    q = sc[S_CURRENT_PER_SOC_A]
    i_dis = max(0.0, (soc - sc[S_SOC_MIN]) * q - _SOC_MARGIN * q)
    i_chg = max(0.0, (sc[S_SOC_MAX] - soc) * q - _SOC_MARGIN * q)
    p_dis_soc = _rint_power(sc, ocv, min(i_dis, ocv * sc[S_INV_2R_PER_OHM]))   # peak power at I = U / 2R
    p_chg_soc = -_rint_power(sc, ocv, -i_chg)
    return (min(sc[S_P_DIS_MAX_W], p_dis_soc), min(sc[S_P_CHG_MAX_W], p_chg_soc),
            p_dis_soc < sc[S_P_DIS_MAX_W], p_chg_soc < sc[S_P_CHG_MAX_W])


@_hot_inline
def _lever_f(sc, tab, idx, t_dem, w_wheel, u1, u2, lever_is_u1, x, sign, limit, out, i):
    """f(x) = sign * P_batt - limit with the lever at x (u_mg1 if ``lever_is_u1``, else c2 with u_mg1
    = u1); writes the point to column i."""
    if lever_is_u1:
        return sign * _operating_point(sc, tab, idx, t_dem, w_wheel, x, u2, 1.0, out, i) - limit
    return sign * _operating_point(sc, tab, idx, t_dem, w_wheel, u1, u2, x, out, i) - limit


@_hot
def _solve_lever(sc, tab, idx, t_dem, w_wheel, u1, u2, lever_is_u1, lo, f_lo, hi, f_hi, slope, sign, limit, out, i):
    """Move one lever into [lo, hi] to where f = sign * P_batt - limit (:func:`_lever_f`) is in
    [-_POWER_TOL_W, 0]: f(lo) = f_lo > 0 (infeasible), f(hi) = f_hi <= 0 (feasible), and column i
    holds the point at hi.

    1. Newton steps from the infeasible end, first with the nominal slope df/dx ``slope`` (0: none),
       then with the secant through the last two infeasible points, while they stay inside the
       bracket and f keeps falling. P_batt is nearly linear in the levers, so this usually lands
       within the tolerance in about three evaluations.
    2. Illinois-modified regula falsi on the bracket, with a bisection step whenever the same end
       has moved twice in a row: f may be flat over part of the bracket (u_mg1 in EV, c2 while MG2
       is not capped), where regula falsi alone crawls. Ends once f is within the tolerance or the
       bracket is narrower than _LEVER_TOL (at a jump of P_batt).
    The feasible end is kept throughout, so the limit holds exactly; column i is left at it.
    """
    # Steps aim at f = -tol/2, the middle of the accepted band [-tol, 0], so that an iterate usually
    # lands inside it (and is kept) rather than just outside it (and is followed by another).
    aim = 0.5 * _POWER_TOL_W
    g_hi = f_hi               # f at hi
    at_hi = True              # does column i hold the point at hi?
    s = slope
    for _ in range(_MAX_NEWTON_STEPS):
        if s == 0.0 or g_hi >= -_POWER_TOL_W:
            break
        x = lo - (f_lo + aim) / s
        if not (min(lo, hi) < x < max(lo, hi)):
            break
        f = _lever_f(sc, tab, idx, t_dem, w_wheel, u1, u2, lever_is_u1, x, sign, limit, out, i)
        if f <= 0.0:
            hi, g_hi, at_hi = x, f, True
            break
        at_hi = False
        if f >= f_lo:
            lo, f_lo = x, f
            break             # flat (or rising): nothing for Newton to go on
        s = (f - f_lo) / (x - lo)
        lo, f_lo = x, f
    w_lo = f_lo + aim         # the Illinois-weighted ends, shifted by aim
    w_hi = g_hi + aim
    last = 0                  # which end moved last: +1 hi, -1 lo
    streak = 0                # how many times in a row it moved
    for _ in range(_MAX_SOLVER_ITERS):
        if abs(hi - lo) <= _LEVER_TOL or g_hi >= -_POWER_TOL_W:
            break
        mid = 0.5 * (lo + hi)
        if streak < 2:
            x = hi - w_hi * (hi - lo) / (w_hi - w_lo)
            if min(lo, hi) < x < max(lo, hi):
                mid = x
        f = _lever_f(sc, tab, idx, t_dem, w_wheel, u1, u2, lever_is_u1, mid, sign, limit, out, i)
        if f <= 0.0:
            hi, g_hi, w_hi, at_hi = mid, f, f + aim, True
            if last == 1:
                w_lo *= 0.5
                streak += 1
            else:
                last, streak = 1, 1
        else:
            lo, w_lo, at_hi = mid, f + aim, False
            if last == -1:
                w_hi *= 0.5
                streak += 1
            else:
                last, streak = -1, 1
    if not at_hi:
        _lever_f(sc, tab, idx, t_dem, w_wheel, u1, u2, lever_is_u1, hi, sign, limit, out, i)


@_hot_inline
def _limit_battery(sc, tab, idx, t_dem, w_wheel, u1, u2, ocv, soc, out, i):
    """Keep the battery inside its power caps and SoC window; the engine or the brakes take over.

    The commanded point is computed here; only a step that breaks a limit goes on to
    :func:`_enforce_limit`.
    """
    p = _operating_point(sc, tab, idx, t_dem, w_wheel, u1, u2, 1.0, out, i)
    p_dis, p_chg, soc_bound_dis, soc_bound_chg = _power_limits(sc, ocv, soc)
    if p > p_dis:
        return _enforce_limit(sc, tab, idx, t_dem, w_wheel, u1, u2, p, 1.0, p_dis,
                              B_SOC if soc_bound_dis else B_BATT, out, i)
    if p < -p_chg:
        return _enforce_limit(sc, tab, idx, t_dem, w_wheel, u1, u2, p, -1.0, p_chg,
                              B_SOC if soc_bound_chg else B_BATT, out, i)
    return p


@_hot
def _enforce_limit(sc, tab, idx, t_dem, w_wheel, u1, u2, p, sign, limit, flag, out, i):
    """Move the levers until ``sign * P_batt <= limit``; return the new P_batt.

    Too much discharge (sign +1): u_mg1 moves towards 1 (more generation); if even 1 is not enough,
    u_mg1 stays at 1 and the lever c2 moves from 1 to -1 (less MG2 torque, no MG1 assist, then forced
    MG1 load). Too much charge (sign -1): u_mg1 moves towards 0 (less generation); if even 0 is not
    enough, the engine stays off and c2 moves from 1 to 0 (less regeneration, the friction brakes take
    the rest). The solver keeps the feasible end of its bracket, so the limits hold exactly; the step
    is flagged.
    """
    if sign > 0.0:
        u_end, c_end = 1.0, -1.0
    else:
        u_end, c_end = min(u1, 0.0), 0.0
    f = sign * p - limit      # at (u1, c2 = 1), in column i
    u1_lever = False
    if u_end != u1:
        f_end = _lever_f(sc, tab, idx, t_dem, w_wheel, u1, u2, True, u_end, sign, limit, out, i)
        u1_lever = f_end <= 0.0
        if u1_lever:
            # Generation moves P_batt by about MG1's rated power per unit of u_mg1.
            # ``u1_lever`` (True here), not the literal: numba would compile _solve_lever once per literal.
            _solve_lever(sc, tab, idx, t_dem, w_wheel, u1, u2, u1_lever, u1, f, u_end, f_end,
                         -sign * sc[S_MG1_RATED_POWER_W], sign, limit, out, i)
        f = f_end             # at (u_end, 1): where the c2 lever starts
    if not u1_lever:
        f_end = _lever_f(sc, tab, idx, t_dem, w_wheel, u_end, u2, False, c_end, sign, limit, out, i)
        if f_end <= 0.0:
            _solve_lever(sc, tab, idx, t_dem, w_wheel, u_end, u2, u1_lever, 1.0, f, c_end, f_end, 0.0, sign, limit,
                         out, i)
        # else nothing is feasible (only with an absurd auxiliary load): the extreme point stands, flagged.
    out[F_CLAMP_FLAGS, i] = int(out[F_CLAMP_FLAGS, i]) | flag
    # The limiter moved the battery power from the commanded p to the limit (and the levers' own clamps
    # at the final point are in the field already).
    out[F_CLAMP_CHANGE_W, i] = max(out[F_CLAMP_CHANGE_W, i], abs(p - out[F_P_BATT_W, i]))
    return out[F_P_BATT_W, i]


@_hot_inline
def _battery(sc, ocv, p_batt, soc, out, i):
    """Rint battery (eq. 10): current, internal power, ohmic loss and the next SoC, at the open-circuit
    voltage of the SoC at the start of the step."""
    u = ocv
    r = sc[S_R_OHM]
    disc = u * u - 4.0 * r * p_batt
    current = (u - math.sqrt(max(disc, 0.0))) * sc[S_INV_2R_PER_OHM]
    out[F_BATT_CURRENT_A, i] = current
    out[F_P_BATT_INTERNAL_W, i] = u * current
    out[F_LOSS_BATT_W, i] = r * current * current
    out[F_SOC, i] = soc - current * sc[S_SOC_PER_A]
    out[F_P_LOSS_W, i] = out[F_LOSS_ENG_W, i] + out[F_LOSS_BATT_W, i]


@_hot_inline
def _engine_thermal(sc, tab, idx, temp_c, ambient_c, out, i):
    """The lumped engine temperature (docs/model.md, "Engine temperature"), after the operating point.

    A cold running engine (``temp_c`` below the operating temperature) burns the extra friction fuel
    ``(k(T) - 1) x fuel(w_eng, 0)`` on top of the map, where k(T) is the friction multiplier; the
    operating point (and so the battery) does not change, only the fuel and the engine loss. Then the
    heat balance, explicit over the step from ``temp_c``: the block takes ``block_heat_fraction`` of the
    engine loss while the engine runs and loses G (T - T_ambient); the thermostat keeps a warming mass
    from passing the operating temperature (the radiator takes the rest). At or above the operating
    temperature no existing output changes: a warm engine is today's model, bit for bit.
    """
    t_op = sc[S_ENG_OPERATING_TEMP_C]
    on = out[F_MODE, i] != MODE_EV
    cold = 0.0
    if on and temp_c < t_op:
        cold = sc[S_ENG_FRICTION_SLOPE_PER_K] * (t_op - temp_c) * _map(
            tab, idx, M_ENG_FUEL, out[F_ENG_SPEED_RAD_PER_S, i], 0.0)[0]
        fuel = out[F_FUEL_RATE_G_PER_S, i] + cold
        p_fuel = fuel * sc[S_LHV_J_PER_G]
        out[F_FUEL_RATE_G_PER_S, i] = fuel
        out[F_P_FUEL_W, i] = p_fuel
        out[F_LOSS_ENG_W, i] = p_fuel - out[F_P_ENG_W, i]
        out[F_P_LOSS_W, i] = out[F_LOSS_ENG_W, i] + out[F_LOSS_BATT_W, i]
    loss = out[F_LOSS_ENG_W, i]
    q_in = sc[S_ENG_BLOCK_HEAT_FRACTION] * loss if on else 0.0
    t_end = temp_c + (q_in - sc[S_ENG_CONDUCTANCE_W_PER_K] * (temp_c - ambient_c)) * sc[S_ENG_K_PER_J]
    if t_end > t_op and t_end > temp_c:
        t_end = max(temp_c, t_op)        # the thermostat: the radiator takes what would heat it further
    stored = (t_end - temp_c) * sc[S_ENG_HEAT_CAPACITY_PER_DT]
    out[F_FUEL_COLD_G_PER_S, i] = cold
    out[F_ENG_TEMP_C, i] = t_end
    out[F_HEAT_EXHAUST_W, i] = loss - q_in
    out[F_HEAT_STORED_W, i] = stored
    out[F_HEAT_REJECTED_W, i] = q_in - stored


@_hot_inline
def _step_one(sc, tab, idx, speed_mps, accel_mps2, u1, u2, soc, temp_c, ambient_c, out, i):
    force = _road_load(sc, speed_mps, accel_mps2)
    t_dem = force * sc[S_WHEEL_RADIUS_M]
    w_wheel = speed_mps * sc[S_INV_WHEEL_RADIUS_PER_M]
    u1 = min(1.0, max(-1.0, u1))
    u2 = min(1.0, max(-1.0, u2))
    # The paper's battery skips the lookup (its curve is flat anyway: the same value either way).
    ocv = _curve(tab, idx, C_OCV, soc)[0] if sc[S_OCV_VARIES] != 0.0 else sc[S_OCV_V]
    p_batt = _limit_battery(sc, tab, idx, t_dem, w_wheel, u1, u2, ocv, soc, out, i)
    _battery(sc, ocv, p_batt, soc, out, i)
    _engine_thermal(sc, tab, idx, temp_c, ambient_c, out, i)


@_hot
def _step_serial(sc, tab, idx, speed_mps, accel_mps2, u1, u2, soc, temp_c, ambient_c, out):
    n = soc.size
    stride = _U0 if speed_mps.size == 1 else _U1
    t_stride = _U0 if temp_c.size == 1 else _U1
    a_stride = _U0 if ambient_c.size == 1 else _U1
    for i in range(n):
        k = np.uint64(i)
        _step_one(sc, tab, idx, speed_mps[k * stride], accel_mps2[k * stride], u1[k], u2[k], soc[k],
                  temp_c[k * t_stride], ambient_c[k * a_stride], out, k)


@njit(cache=True, parallel=True)
def _step_parallel(sc, tab, idx, speed_mps, accel_mps2, u1, u2, soc, temp_c, ambient_c, out):
    n = soc.size
    stride = _U0 if speed_mps.size == 1 else _U1
    t_stride = _U0 if temp_c.size == 1 else _U1
    a_stride = _U0 if ambient_c.size == 1 else _U1
    for i in prange(n):
        k = np.uint64(i)
        _step_one(sc, tab, idx, speed_mps[k * stride], accel_mps2[k * stride], u1[k], u2[k], soc[k],
                  temp_c[k * t_stride], ambient_c[k * a_stride], out, k)


PARALLEL_THRESHOLD = 1024
"""From this batch size on, the kernel runs on all of numba's threads; below it, the serial loop
(measured on 2 cores: at N = 512 the two are even, at N = 1024 the parallel loop takes 26 us a call
against 40 us)."""


_compile_noted = False


def _note_first_compile() -> None:
    """Print one line to stderr before the first call of a process if numba has no cached kernel yet
    (a fresh install or a new numba: the compilation takes several seconds, once; README, "First run").
    Reads numba's cache index path, a private attribute: if that ever fails, nothing is printed."""
    global _compile_noted
    _compile_noted = True
    try:
        cached = os.path.exists(_step_serial._cache._cache_file._index_path)
    except Exception:  # noqa: BLE001 - numba internals changed: stay silent
        return
    if not cached:
        print("phev-marl: compiling the simulator (first run only, about 10 s) ...", file=sys.stderr, flush=True)


def step_batch(kp: KernelParams, speed_mps, accel_mps2, u_mg1, u_mg2, soc, out, eng_temp_c=None,
               ambient_temp_c=None) -> None:
    """Advance N vehicles by one step, writing column i of ``out`` for vehicle i.

    ``speed_mps`` and ``accel_mps2`` have shape (N,) or (1,) (one cycle point shared by all vehicles).
    Commands are clipped to [-1, 1]. No validation here: see :class:`phev_marl.sim.Simulator`.
    Both loops call the same scalar ``_step_one``: results are bit-for-bit the same (a test).
    ``eng_temp_c`` (the engine temperature at the start of the step) and ``ambient_temp_c``, float64
    arrays of shape (N,) or (1,): None is the warm engine, held at its operating temperature (both at
    ``eng_operating_temp_c``: no cold friction, no cooling), which is the model without a thermal state.
    """
    sc, tab, idx = kp
    # The warm default is a view of the operating temperature in sc: the same array type as a caller's
    # temperatures (one numba specialisation), and nothing allocated.
    warm = sc[S_ENG_OPERATING_TEMP_C:S_ENG_OPERATING_TEMP_C + 1]
    temp = warm if eng_temp_c is None else eng_temp_c
    ambient = warm if ambient_temp_c is None else ambient_temp_c
    if not _compile_noted:
        _note_first_compile()
    if out.shape[1] == 1 and out.base is not None and out.base.shape == (2, N_FIELDS):
        # One vehicle from output_buffer(1): numba types a (N_FIELDS, 1) array as C-ordered, every wider
        # buffer as F-ordered, and would compile the whole kernel twice (about 7 s of a cold start).
        # The loops touch only the first soc.size columns, so they run on the two-column F-ordered base.
        out = out.base.T
    if soc.size >= PARALLEL_THRESHOLD:
        _step_parallel(sc, tab, idx, speed_mps, accel_mps2, u_mg1, u_mg2, soc, temp, ambient, out)
    else:
        _step_serial(sc, tab, idx, speed_mps, accel_mps2, u_mg1, u_mg2, soc, temp, ambient, out)


def output_buffer(n: int) -> np.ndarray:
    """A zeroed output buffer for ``n`` vehicles: shape (N_FIELDS, n), stored vehicle-major.

    It is the transpose of a C-ordered (n, N_FIELDS) array, so the 41 values one vehicle writes lie in
    six adjacent cache lines. With field-major storage (one contiguous row per field) the kernel runs
    2-2.6x slower at n = 4096, where the rows, 32 KiB apart, also alias in the L1 cache
    (``benchmarks/bench_sim.py`` measures both in the same run). Any (N_FIELDS, n) float64 array works
    with :func:`step_batch`; this layout is the fast one and the one every caller in the package uses,
    so numba compiles one specialisation. For ``n = 1`` the buffer is the first column of a two-column
    one, which :func:`step_batch` hands to the kernel in its place (numba would type a lone column as
    C-ordered, a second specialisation).
    """
    n = int(n)
    if n == 1:
        return np.zeros((2, N_FIELDS), dtype=np.float64).T[:, :1]
    return np.zeros((n, N_FIELDS), dtype=np.float64).T


BAD_SPEED_NEGATIVE, BAD_SOC_WINDOW = 6, 7


@_hot
def check_step_inputs(speed_mps, accel_mps2, u_mg1, u_mg2, soc, soc_min, soc_max):
    """0 if the step inputs are valid, else the first problem: k = 1..5 if input k (speed, accel,
    u_mg1, u_mg2, soc) holds NaN or inf, BAD_SPEED_NEGATIVE, or BAD_SOC_WINDOW. One pass."""
    for k, arr in enumerate((speed_mps, accel_mps2, u_mg1, u_mg2, soc)):
        for j in range(arr.size):
            if not math.isfinite(arr[j]):
                return k + 1
    for j in range(speed_mps.size):
        if speed_mps[j] < 0.0:
            return BAD_SPEED_NEGATIVE
    for j in range(soc.size):
        if soc[j] < soc_min or soc[j] > soc_max:
            return BAD_SOC_WINDOW
    return 0


@_hot
def all_finite(a):
    for k in range(a.size):
        if not math.isfinite(a[k]):
            return False
    return True


def best_charge_efficiency(vehicle) -> float:
    """Max over series power of (battery internal charge power) / (fuel chemical power), by the kernel."""
    kp = kernel_params(vehicle)
    powers = np.linspace(0.05, 1.0, 96)
    n = powers.size
    out = output_buffer(n)
    zeros = np.zeros(1)
    soc = np.full(n, 0.5 * (vehicle.battery.soc_min + vehicle.battery.soc_max))
    # Vehicle at rest (no road load), MG1 generating: every watt of fuel that ends in the cells.
    step_batch(kp, zeros, zeros, powers, np.ones(n), soc, out)
    gain = -out[F_P_BATT_INTERNAL_W] / np.maximum(out[F_P_FUEL_W], 1e-9)
    return float(np.max(gain))


BRAKING_DECEL_MPS2: float = 1.0
"""Deceleration of the braking behind :func:`braking_soc_table`, m/s^2 (the drive cycles' stops brake at
about 1 m/s^2; a slower stop gives the road loads more time, a faster one meets MG2's limit)."""


def braking_soc_table(vehicle, speed_step_mps: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The SoC an all-electric stop returns, by the kernel: ``(speed_mps, soc_gain)`` on a grid from 0
    to the vehicle's top speed.

    Each grid speed brakes to a standstill at :data:`BRAKING_DECEL_MPS2` with the engine off and MG2
    meeting the demand (regenerating what its envelope and the battery take; the friction brakes the
    rest), then stands; ``soc_gain`` is its SoC at the end less that of a car that stood all along (the
    auxiliaries draw the same in both): for the reference car 0.90 of the kinetic energy at 50 km/h,
    0.81 at 100 and 0.74 at 131 km/h (MG2's and the cells' losses and the road loads take the rest).
    """
    v_top = float(vehicle.max_vehicle_speed_mps)
    speeds = np.arange(0.0, v_top + speed_step_mps, speed_step_mps)
    speeds[-1] = min(speeds[-1], v_top)
    n = speeds.size
    kp = kernel_params(vehicle)
    out = output_buffer(n)
    soc0 = 0.5 * (vehicle.battery.soc_min + vehicle.battery.soc_max)
    soc = np.full(n, soc0)
    a = BRAKING_DECEL_MPS2
    u1, u2 = np.zeros(n), np.ones(n)
    for k in range(int(np.ceil(speeds.max() / a)) + 1):
        v_start = np.maximum(speeds - a * k, 0.0)
        v_end = np.maximum(v_start - a * vehicle.dt_s, 0.0)
        step_v = 0.5 * (v_start + v_end)
        accel = (v_end - v_start) / vehicle.dt_s
        step_batch(kp, step_v, accel, u1, u2, soc, out)
        soc = out[F_SOC].copy()
    return speeds, soc - soc[0]  # speeds[0] = 0: the car that stood
