"""Physics tests of the shared simulator: energy audit, cycle following, SoC window, batching."""

from __future__ import annotations

import csv
import dataclasses
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from phev_marl import cycles
from phev_marl._data import data_root
from phev_marl.sim import (
    BatteryParams,
    ConstantController,
    Curve1D,
    Map2D,
    Simulator,
    StepOutput,
    ThermostatController,
    load_vehicle,
    simulate,
)
from phev_marl.sim import kernel as K
from phev_marl.sim.params import RPM_PER_RAD_PER_S

VEH = load_vehicle()
SIM = Simulator(VEH)


class RandomController:
    """Uniform random commands in [-1.2, 1.2] (out of range on purpose), from a seeded generator."""

    def __init__(self, seed: int = 0, low: float = -1.2, high: float = 1.2) -> None:
        self.seed, self.low, self.high = seed, low, high

    def reset(self, n, cycle, vehicle):
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, obs):
        n = obs.soc.size
        return self.rng.uniform(self.low, self.high, n), self.rng.uniform(self.low, self.high, n)


class Replay:
    def __init__(self, u1, u2):
        self.u1, self.u2 = np.atleast_2d(u1.T).T, np.atleast_2d(u2.T).T

    def __call__(self, obs):
        return self.u1[obs.step], self.u2[obs.step]


def _independent_residual(tr: dict) -> np.ndarray:
    """Energy balance rebuilt from torques, speeds and the battery current, not from the kernel's sums."""
    b = VEH.battery
    current = tr["batt_current_a"]
    p_cells = b.open_circuit_voltage_v * current
    p_fuel = tr["fuel_rate_g_per_s"] * VEH.engine.fuel_lhv_j_per_g
    p_eng = tr["eng_torque_nm"] * tr["eng_speed_rad_per_s"]
    loss_eng = p_fuel - p_eng
    loss_batt = b.internal_resistance_ohm * current**2
    w = tr["wheel_speed_rad_per_s"]
    p_wheel = tr["t_wheel_nm"] * w
    p_brake = -tr["t_brake_nm"] * w
    return p_fuel + p_cells - (p_wheel + loss_eng + tr["loss_mg1_w"] + tr["loss_mg2_w"] + loss_batt + p_brake
                               + b.aux_power_w)


@pytest.mark.parametrize("cycle", ["udds", "wltc", "us06", "artemis_urban"])
@pytest.mark.parametrize("controller", [ThermostatController(), RandomController(1)], ids=["thermostat", "random"])
def test_energy_closes_every_step(cycle, controller):
    res = simulate(controller, cycle, 0.3, simulator=SIM)
    tr = res.trace
    scale = np.abs(tr["p_fuel_w"]) + np.abs(tr["p_batt_internal_w"]) + np.abs(tr["p_wheel_w"]) + 1.0
    resid = _independent_residual(tr)
    assert np.all(np.abs(resid) <= 1e-9 * scale), np.max(np.abs(resid) / scale)
    # The pieces are consistent with each other: bus balance, Rint terminal power, torque balance.
    bus = tr["p_mg1_elec_w"] + tr["p_mg2_elec_w"] + tr["p_aux_w"]
    np.testing.assert_allclose(tr["p_batt_w"], bus, rtol=0, atol=1e-9 * scale.max())
    b = VEH.battery
    rint = b.open_circuit_voltage_v * tr["batt_current_a"] - b.internal_resistance_ohm * tr["batt_current_a"] ** 2
    np.testing.assert_allclose(tr["p_batt_w"], rint, rtol=0, atol=1e-6)
    d = VEH.driveline
    shaft = tr["eng_torque_nm"] - d.mg1_to_engine_ratio * tr["mg1_torque_nm"]
    wheel = d.mg2_to_wheel_ratio * tr["mg2_torque_nm"] + d.engine_to_wheel_ratio * shaft * tr["clutch_closed"] \
        + tr["t_brake_nm"]
    np.testing.assert_allclose(tr["t_wheel_nm"], wheel, rtol=0, atol=1e-9)
    # In series and EV the engine shaft is balanced by MG1 (nothing reaches the wheels through it).
    open_clutch = tr["clutch_closed"] == 0
    np.testing.assert_allclose(shaft[open_clutch], 0.0, atol=1e-9)
    assert abs(res.summary["energy_residual_j"]) < 1e-6 * tr["p_fuel_w"].sum() + 1e-3


@pytest.mark.parametrize("cycle", cycles.available())
def test_cycle_followed_or_shortfall_reported(cycle):
    for controller in (ThermostatController(), RandomController(2)):
        tr = simulate(controller, cycle, 0.3, simulator=SIM).trace
        short = tr["shortfall_nm"]
        np.testing.assert_allclose(short, np.maximum(tr["t_dem_nm"] - tr["t_wheel_nm"], 0.0), atol=1e-12)
        followed = short <= 1e-9 * np.maximum(1.0, np.abs(tr["t_dem_nm"]))
        np.testing.assert_allclose(tr["t_wheel_nm"][followed], tr["t_dem_nm"][followed], rtol=1e-12, atol=1e-9)
        # Never more than demanded, and every shortfall carries its flag.
        assert np.all(tr["t_wheel_nm"] <= tr["t_dem_nm"] + 1e-9)
        flagged = (tr["clamp_flags"].astype(int) & K.B_SHORT) != 0
        assert np.all(flagged[~followed])


def test_thermostat_follows_standard_cycles_without_shortfall():
    for cycle in ("udds", "wltc", "hwfet", "nedc", "artemis_rural"):
        assert simulate(ThermostatController(), cycle, 0.3, simulator=SIM).summary["shortfall_steps"] == 0


@settings(max_examples=25, deadline=None)
@given(
    soc0=st.floats(0.15, 0.85),
    seed=st.integers(0, 2**31 - 1),
    low=st.sampled_from([-1.0, -3.0, 0.5, 0.99]),
    high=st.sampled_from([1.0, 3.0, -0.5, -0.99]),
    start=st.integers(0, 1700),
)
@example(soc0=0.1875, seed=800, low=0.5, high=-0.99, start=799)  # engine at WOT with MG1 assist at soc_min
def test_soc_stays_in_window_under_adversarial_actions(soc0, seed, low, high, start):
    lo, hi = min(low, high), max(low, high)
    cyc = cycles.load("wltc").segment(start, start + 100)
    tight = dataclasses.replace(VEH, battery=dataclasses.replace(VEH.battery, soc_min=0.29, soc_max=0.31))
    for veh, s0 in ((VEH, soc0), (tight, 0.29 + 0.02 * (soc0 - 0.15) / 0.7)):
        tr = simulate(RandomController(seed, lo, hi), cyc, s0, vehicle=veh).trace
        b = veh.battery
        assert np.all(tr["soc"] >= b.soc_min - 1e-12) and np.all(tr["soc"] <= b.soc_max + 1e-12)
        assert np.all(tr["p_batt_w"] <= b.max_discharge_power_w + 1e-6)
        assert np.all(tr["p_batt_w"] >= -b.max_charge_power_w - 1e-6)


def test_mg2_covering_the_demand_leaves_nothing_to_round_off():
    """When MG2 alone delivers the demand, the clutch stays open and the brakes idle, whatever
    i2 * (t_dem / i2) rounds to (a bug once ran the engine in parallel for 1e-14 N m on a few steps
    per cycle)."""
    rng = np.random.default_rng(5)
    n = 50_000
    v, a = rng.uniform(0.5, 30, n), rng.uniform(-3, 1.5, n)
    out = SIM.step(v, a, np.zeros(n), np.ones(n), np.full(n, 0.5))
    covered = np.abs(out.mg2_torque_nm * VEH.driveline.mg2_to_wheel_ratio - out.t_dem_nm) <= 1e-9 * np.abs(out.t_dem_nm)
    assert covered.sum() > 0.8 * n
    assert np.all(out.mode[covered] == K.MODE_EV)
    assert np.all(out.fuel_rate_g_per_s[covered] == 0.0)
    assert np.all(out.t_gb_nm[covered] == 0.0) and np.all(out.t_brake_nm[covered] == 0.0)
    assert np.all(out.t_brake_nm <= 0.0) and np.all(out.p_brake_w >= 0.0)


def _check_limited_steps(v, a, u1, u2, soc):
    """Every limited step ends inside its limit and gives away at most the solver's tolerance of the
    allowed power, unless the feasible set ends there (a jump: the lever one step back towards the
    command breaks the limit) or the last lever is at its end. Returns (limited, within tolerance)."""
    out = SIM.step(v, a, u1, u2, soc)
    limited = np.flatnonzero(out.clamp_flags.astype(int) & (K.B_BATT | K.B_SOC))
    sc, tab, idx = SIM.kp
    col, z = K.output_buffer(2), np.uint64(0)  # column 0; the F-ordered specialisation the kernel uses
    n_tol = 0
    for i in limited:
        t_dem, w = out.t_dem_nm[i], out.wheel_speed_rad_per_s[i]
        p_dis, p_chg, _, _ = K._power_limits(sc, float(VEH.battery.ocv_v(soc[i])), soc[i])
        u1c, u2c = min(1.0, max(-1.0, u1[i])), min(1.0, max(-1.0, u2[i]))
        p_cmd = K._operating_point(sc, tab, idx, t_dem, w, u1c, u2c, 1.0, col, z)
        sign, limit = (1.0, p_dis) if p_cmd > p_dis else (-1.0, p_chg)
        p = out.p_batt_w[i]
        assert sign * p <= limit, (i, p, limit)      # the limit holds exactly
        if sign * p >= limit - K._POWER_TOL_W:
            n_tol += 1
            continue
        u_app, c2 = out.u_mg1_applied[i], out.mg2_cap[i]
        if c2 == 1.0:
            back = K._operating_point(sc, tab, idx, t_dem, w, u_app + np.sign(u1c - u_app) * 1e-9, u2c, 1.0, col, z)
        elif c2 == (-1.0 if sign > 0 else 0.0):
            continue                                 # the last lever at its end: nothing more to give
        else:
            back = K._operating_point(sc, tab, idx, t_dem, w, u_app, u2c, c2 + 1e-9, col, z)
        assert sign * back > limit, (i, v[i], a[i], u1[i], u2[i], soc[i], p, limit)
    return limited.size, n_tol


def test_battery_limiter_meets_the_limit_or_the_end_of_its_levers():
    n = 20_000
    rng = np.random.default_rng(11)
    v, a = rng.uniform(0, 45, n), rng.uniform(-4, 4, n)
    u1, u2 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    soc = np.where(rng.uniform(size=n) < 0.3, rng.choice([VEH.battery.soc_min, VEH.battery.soc_max], n),
                   rng.uniform(0.15, 0.85, n))
    n_lim, n_tol = _check_limited_steps(v, a, u1, u2, soc)
    assert n_lim > 500 and n_tol > 0.9 * n_lim, (n_lim, n_tol)


def _soc_at_window_limit(p_w, side):
    """The SoC at which the SoC-window limit on discharge (side +1) or charge (-1) is p_w [W]."""
    b = VEH.battery
    u, r = b.open_circuit_voltage_v, b.internal_resistance_ohm
    q = b.capacity_c / VEH.dt_s
    if side > 0:
        return b.soc_min + K._SOC_MARGIN + (u - np.sqrt(u * u - 4 * r * p_w)) / (2 * r) / q
    return b.soc_max - K._SOC_MARGIN - (-u + np.sqrt(u * u + 4 * r * p_w)) / (2 * r) / q


@pytest.mark.parametrize("case", ["discharge, EV", "charge, engine off", "charge, generating"])
def test_battery_limiter_on_steps_just_over_the_limit(case):
    """Steps 1 mW or 1 W over an SoC-window limit, where the levers are flat over part of their range
    (u_mg1 in EV, c2 while MG2 is not capped): a regula falsi alone crawls there (a bug once left such
    steps up to 13 kW short of the limit)."""
    rng = np.random.default_rng(len(case))
    n = 3000
    b = VEH.battery
    v = rng.uniform(0, 35, n)
    v[: n // 10] = 0.0
    if case == "discharge, EV":
        a, u1 = rng.uniform(-0.5, 2, n), rng.uniform(-1, 0, n)
    else:
        a = rng.uniform(-3, -0.05, n)
        u1 = rng.uniform(-1, 0, n) if case == "charge, engine off" else rng.uniform(0.01, 1, n)
    u2 = rng.uniform(-1, 1, n)
    p = SIM.step(v, a, u1, u2, np.full(n, 0.5)).p_batt_w.copy()
    side = 1 if case.startswith("discharge") else -1
    for delta in (1e-3, 1.0):
        ok = (delta < side * p) & (side * p < (b.max_discharge_power_w if side > 0 else b.max_charge_power_w))
        soc = _soc_at_window_limit(side * p[ok] - delta, side)
        keep = (soc >= b.soc_min) & (soc <= b.soc_max)
        n_lim, n_tol = _check_limited_steps(v[ok][keep], a[ok][keep], u1[ok][keep], u2[ok][keep], soc[keep])
        assert n_lim > 500 and n_tol > 0.95 * n_lim, (delta, n_lim, n_tol)


def test_batched_equals_single_bit_for_bit():
    cyc = cycles.load("udds")
    n = 7
    soc0 = np.linspace(0.16, 0.84, n)
    rng = np.random.default_rng(3)
    u1 = rng.uniform(-1.1, 1.1, (cyc.n_steps, n))
    u2 = rng.uniform(-1.1, 1.1, (cyc.n_steps, n))
    batch = simulate(Replay(u1, u2), cyc, soc0, simulator=SIM)
    for i in range(n):
        single = simulate(Replay(u1[:, i], u2[:, i]), cyc, float(soc0[i]), simulator=SIM)
        for name in K.FIELDS:
            assert np.array_equal(batch.trace[name][:, i], single.trace[name]), name
        assert batch.summary[i] == single.summary


def test_parallel_kernel_equals_serial():
    n = K.PARALLEL_THRESHOLD + 5
    rng = np.random.default_rng(4)
    v = rng.uniform(0, 40, n)
    a = rng.uniform(-3, 3, n)
    u1, u2 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    soc = rng.uniform(0.15, 0.85, n)
    big = SIM.step(v, a, u1, u2, soc)
    mid = SIM.step(v[:100], a[:100], u1[:100], u2[:100], soc[:100])  # the serial loop
    assert np.array_equal(big.buffer[:, :100], mid.buffer)
    for i in rng.choice(n, 20, replace=False):
        one = SIM.step(v[i:i + 1], a[i:i + 1], u1[i:i + 1], u2[i:i + 1], soc[i:i + 1])
        assert np.array_equal(big.buffer[:, i], one.buffer[:, 0])


def test_split_cycle_additivity():
    udds = cycles.load("udds")
    split = 507
    assert udds.speed_mps[split] == 0.0
    a, b = udds.segment(0, split), udds.segment(split, udds.duration_s)
    rng = np.random.default_rng(5)
    u1 = rng.uniform(-1, 1, udds.n_steps)
    u2 = rng.uniform(-1, 1, udds.n_steps)
    whole = simulate(Replay(u1, u2), udds, 0.3, simulator=SIM)
    first = simulate(Replay(u1[:split], u2[:split]), a, 0.3, simulator=SIM)
    second = simulate(Replay(u1[split:], u2[split:]), b, first.summary["soc_end"], simulator=SIM)
    assert first.summary["fuel_g"] + second.summary["fuel_g"] == pytest.approx(whole.summary["fuel_g"], rel=1e-12)
    assert second.summary["soc_end"] == whole.summary["soc_end"]
    for name in ("fuel_rate_g_per_s", "soc", "p_batt_w"):
        assert np.array_equal(np.concatenate([first.trace[name], second.trace[name]]), whole.trace[name])


def test_positive_wheel_energy_matches_independent_road_load_integration():
    with open(data_root() / "cycles" / "udds.csv") as fh:
        rows = list(csv.DictReader(fh))
    v = np.array([float(r["speed_kmh"]) for r in rows]) / 3.6
    body = VEH.body
    f_a, f_b, f_c = body.coastdown_a_n, body.coastdown_b_n_per_mps, body.coastdown_c_n_per_mps2
    mass = body.mass_kg * (1 + body.rotating_mass_factor)
    energy = 0.0
    for k in range(len(v) - 1):  # trapezoidal-speed step, as docs/model.md states
        vm, acc = 0.5 * (v[k] + v[k + 1]), v[k + 1] - v[k]
        force = mass * acc + ((f_a + f_b * vm + f_c * vm * vm) if vm > 0 else 0.0)
        energy += max(force * vm, 0.0)
    tr = simulate(ThermostatController(), "udds", 0.3, simulator=SIM).trace
    assert np.sum(np.maximum(tr["p_dem_w"], 0.0)) == pytest.approx(energy, rel=1e-12)
    assert np.sum(np.maximum(tr["p_wheel_w"], 0.0)) == pytest.approx(energy, rel=1e-9)
    # About 1.4 kWh for this car on UDDS: a sanity bound on the units.
    assert 1.1e3 * 3600 < energy < 1.7e3 * 3600


def test_map_lookup_hand_computed():
    x, y = np.array([0.0, 1.0, 3.0]), np.array([10.0, 20.0])
    z = np.array([[1.0, 2.0], [3.0, 5.0], [7.0, 11.0]])
    # (x=2, y=15): between rows 1 and 2 half way, columns half way: ((3+5)/2 + (7+11)/2)/2 = 6.5
    assert K.interp2(x, y, z, 2.0, 15.0) == (6.5, False)
    assert K.interp2(x, y, z, 0.5, 10.0) == (2.0, False)
    assert K.interp2(x, y, z, -1.0, 25.0) == (2.0, True)  # clamped to (0, 20) and flagged
    assert K.interp1(x, np.array([0.0, 2.0, 4.0]), 2.0) == (3.0, False)
    assert K.interp1(x, np.array([0.0, 2.0, 4.0]), 5.0) == (4.0, True)
    # The last node exactly, although 1/49 is not a binary fraction (the lookup multiplies by it).
    x2, y2, z2 = np.array([0.0, 49.0]), np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 3.0]])
    assert K.interp2(x2, y2, z2, 49.0, 0.0) == (1.0, False)
    assert K.interp2(x2, y2, z2, 1e9, 1.0) == (3.0, True)
    assert K.interp2(x2, y2, z2, 24.5, 1.0)[0] == pytest.approx(1.5, rel=1e-15)  # inside a cell: to round-off


def test_engine_map_scaled_grid_points_match_source_csv():
    eng = VEH.engine
    prov = VEH.provenance["engine"]
    ts, ss = prov["torque_scale"], prov["speed_scale"]
    with open(data_root() / "components" / "engine_advisor_prius_jpn_1p5L_fuel_gps.csv") as fh:
        rows = list(csv.reader(fh))
    torques = [float(t) for t in rows[0][1:]]
    for r in (rows[1], rows[5], rows[-1]):
        rpm = float(r[0])
        wot = np.interp(rpm / RPM_PER_RAD_PER_S * ss, eng.max_torque.x, eng.max_torque.y)
        for j in (0, 4, 11):
            if torques[j] * ts > wot * (1 + 1e-9):
                continue          # above full load: masked (tests/test_model_physics.py)
            got, outside = K.interp2(eng.fuel_map.x, eng.fuel_map.y, eng.fuel_map.z, rpm / RPM_PER_RAD_PER_S * ss,
                                     torques[j] * ts)
            assert not outside
            assert got == pytest.approx(float(r[j + 1]) * ts * ss, rel=1e-12)
    # Ratings are met by the scaled curves.
    assert np.max(eng.max_torque.y) == pytest.approx(175.0)
    assert np.max(eng.max_torque.x * eng.max_torque.y) == pytest.approx(107e3, rel=1e-9)
    assert np.max(VEH.mg2.max_torque.x * VEH.mg2.max_torque.y) == pytest.approx(135e3, rel=1e-9)
    assert np.max(VEH.mg1.max_torque.y) == pytest.approx(180.0)


def test_engine_efficiency_and_optimal_line_are_physical():
    eng = VEH.engine
    ool = eng.optimal_line
    assert np.all(np.diff(ool.y) >= 0)
    torque = ool.x[1:] / ool.y[1:]
    assert np.all(torque <= np.interp(ool.y[1:], eng.max_torque.x, eng.max_torque.y) + 1e-9)
    fuel = np.array([K.interp2(eng.fuel_map.x, eng.fuel_map.y, eng.fuel_map.z, w, t)[0]
                     for w, t in zip(ool.y[1:], torque)])
    eff = ool.x[1:] / (fuel * eng.fuel_lhv_j_per_g)
    assert 0.36 < eff.max() < 0.40  # the ADVISOR map's 38.5 % peak (BSFC preserved by the scaling)
    assert 0.30 < VEH.charge_equivalent_efficiency < eff.max()


def test_braking_soc_is_a_share_of_the_kinetic_energy_and_matches_a_simulated_stop():
    """What an electric stop returns: zero at rest, rising with speed, never more than the kinetic energy
    (in SoC), 0.55-0.95 of it above 50 km/h (MG2's and the cells' losses and the road loads take the
    rest, the drag a larger share the faster), and the SoC gain of a stop driven through ``simulate`` on a cycle over standing as long."""
    from phev_marl.cycles import DriveCycle
    from phev_marl.sim.simulate import ConstantController, simulate

    bat, body = VEH.battery, VEH.body
    e_cell_j = bat.capacity_ah * 3600.0 * bat.open_circuit_voltage_v
    v = np.linspace(0.0, VEH.max_vehicle_speed_mps, 60)
    gain = VEH.braking_soc(v)
    kinetic = 0.5 * body.mass_kg * (1.0 + body.rotating_mass_factor) * v ** 2 / e_cell_j
    assert gain[0] == 0.0 and np.all(np.diff(gain) >= -1e-12)
    assert np.all(gain <= kinetic + 1e-12)
    fast = v > 50 / 3.6
    share = gain[fast] / kinetic[fast]
    assert np.all((share > 0.55) & (share < 0.95))
    assert np.all(np.diff(gain[v > 60 / 3.6] / kinetic[v > 60 / 3.6]) < 0)  # the drag takes more, faster
    # A stop from 100 km/h at 1 m/s^2 on a cycle, EV (MG1 idle, MG2 meets the demand).
    v0 = 100 / 3.6
    speed = np.concatenate([np.maximum(v0 - np.arange(0.0, 29.0), 0.0), [0.0]])
    cyc = DriveCycle("stop", np.arange(speed.size, dtype=float), speed)
    standing = DriveCycle("stand", cyc.time_s, np.zeros(speed.size))
    soc_stop, soc_stand = (simulate(ConstantController(0.0, 1.0), c, 0.5).summary["soc_end"] for c in (cyc, standing))
    assert soc_stop - soc_stand == pytest.approx(float(VEH.braking_soc(v0)), rel=0.02)


def test_modes_and_limits_behave():
    out = SIM.step([20.0] * 4, [0.0] * 4, [0.0, 0.5, -1.0, 0.0], [1.0, 1.0, 0.0, -1.0], [0.3] * 4)
    assert list(out.mode) == [0, 1, 2, 2]
    assert out.fuel_rate_g_per_s[0] == 0.0 and out.p_batt_w[1] < 0  # series charges
    assert out.mg1_torque_nm[2] < 0  # MG1 assists in parallel with u_mg1 = -1
    assert out.mg2_torque_nm[3] < 0 and out.eng_torque_nm[3] > 0  # engine drives, MG2 generates
    # Below the clutch speed (low vehicle speed), a large demand stays with MG2.
    low = SIM.step([3.0], [2.5], [0.0], [0.0], [0.3])
    assert low.mode[0] == 0 and low.clutch_closed[0] == 0
    assert int(low.clamp_flags[0]) & K.B_CLUTCH
    # Braking regenerates; friction takes what MG2 cannot.
    brake = SIM.step([20.0], [-3.5], [0.0], [1.0], [0.3])
    assert brake.mg2_torque_nm[0] < 0 and brake.p_brake_w[0] > 0 and brake.p_batt_w[0] < 0


def test_step_writes_into_given_buffer_and_allocates_no_output():
    out = StepOutput(3)
    buf = out.buffer
    res = SIM.step(np.full(3, 10.0), np.zeros(3), np.zeros(3), np.ones(3), np.full(3, 0.3), out=out)
    assert res is out and res.buffer is buf
    with pytest.raises(ValueError, match="room for 3 vehicles"):
        SIM.step(np.full(2, 10.0), np.zeros(2), np.zeros(2), np.ones(2), np.full(2, 0.3), out=out)


def test_sim_imports_no_learning_or_env_framework():
    code = textwrap.dedent(
        """
        import sys
        for name in ("torch", "torchrl", "tensordict", "gymnasium", "pettingzoo", "hydra", "omegaconf"):
            sys.modules[name] = None  # any import of these now fails
        import phev_marl.sim
        from phev_marl.sim import simulate, ThermostatController
        print(simulate(ThermostatController(), "udds", 0.3).summary["shortfall_steps"])
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0"


# ----------------------------------------------------------------------------------------- bad input
def test_bad_parameters_name_the_field():
    b = VEH.battery
    with pytest.raises(ValueError, match="soc_min < soc_max"):
        dataclasses.replace(b, soc_min=0.9)
    with pytest.raises(ValueError, match="battery.capacity_ah"):
        dataclasses.replace(b, capacity_ah=-1.0)
    with pytest.raises(ValueError, match="body.mass_kg"):
        dataclasses.replace(VEH.body, mass_kg=0.0)
    with pytest.raises(ValueError, match="driveline.mg2_to_wheel_ratio"):
        dataclasses.replace(VEH.driveline, mg2_to_wheel_ratio=-8.5)
    with pytest.raises(ValueError, match="strictly increasing"):
        Curve1D(np.array([0.0, 2.0, 1.0]), np.zeros(3), name="bad")
    with pytest.raises(ValueError, match="bad.z has shape"):
        Map2D(np.arange(3.0), np.arange(2.0), np.zeros((2, 2)), name="bad")
    with pytest.raises(ValueError, match="NaN"):
        Map2D(np.arange(2.0), np.arange(2.0), np.array([[0.0, np.nan], [1.0, 1.0]]), name="bad")
    with pytest.raises(ValueError, match="Rint"):
        BatteryParams(350.0, 0.15, 54.3, 0.2, 0.8, 300e3, 100e3)


def test_bad_vehicle_files(tmp_path):
    with pytest.raises(ValueError, match="unknown vehicle 'nope'"):
        load_vehicle("nope")
    src = (data_root() / "vehicles" / "immd_phev.toml").read_text()
    (tmp_path / "vehicles").mkdir()
    bad = tmp_path / "vehicles" / "bad.toml"
    bad.write_text(src.replace("[battery]", "[batteryx]"))
    with pytest.raises(ValueError, match=r"missing section \[battery\]"):
        load_vehicle(bad)
    bad.write_text(src.replace("soc_min = 0.15", "soc_min = 0.95"))
    with pytest.raises(ValueError, match="soc_min"):
        load_vehicle(bad)
    bad.write_text(src.replace("mass_kg = 1644.3", "mass_kgs = 1644.3"))
    with pytest.raises(ValueError, match="mass_kgs"):
        load_vehicle(bad)


def test_bad_step_and_simulate_inputs():
    with pytest.raises(ValueError, match="u_mg1 contains NaN"):
        SIM.step([10.0], [0.0], [np.nan], [1.0], [0.3])
    with pytest.raises(ValueError, match="soc must lie in the window"):
        SIM.step([10.0], [0.0], [0.0], [1.0], [0.95])
    with pytest.raises(ValueError, match="u_mg2 has 3 values, expected 2"):
        SIM.step([10.0, 10.0], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0, 1.0], [0.3, 0.3])
    with pytest.raises(ValueError, match="outside the SoC window"):
        simulate(ConstantController(), "udds", 0.05, simulator=SIM)
    with pytest.raises(ValueError, match="returned NaN"):
        simulate(lambda obs: (np.full(obs.soc.size, np.nan), np.ones(obs.soc.size)), "udds", 0.3, simulator=SIM)


# ------------------------------------------------------------------------------- simulate(record=...)
class LastStepController:
    """Reads ``obs.last`` (the previous step's outputs), as ECMS-like controllers may: charges in series
    after a step in EV, drives on MG2 after any other."""

    def __call__(self, obs):
        n = obs.soc.size
        if obs.last is None:
            return np.zeros(n), np.ones(n)
        return np.where(obs.last.mode == 0, 0.4, 0.0) * (obs.soc < 0.5), np.ones(n)


def _same_summaries(a, b) -> None:
    """Equal bit for bit: repr round-trips floats exactly and tells 1 from 1.0, 0.0 from -0.0."""
    a, b = ([a] if isinstance(a, dict) else a), ([b] if isinstance(b, dict) else b)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert {k: repr(v) for k, v in x.items()} == {k: repr(v) for k, v in y.items()}


SUMMARY_CONTROLLERS = [ConstantController(), ThermostatController(), RandomController(2), LastStepController()]


@pytest.mark.parametrize("controller", SUMMARY_CONTROLLERS, ids=["constant", "thermostat", "random", "last"])
@pytest.mark.parametrize("soc0", [0.3, np.array([0.3]), np.array([0.16, 0.3, 0.55, 0.84])], ids=["1", "1-array", "4"])
def test_summary_mode_equals_recording_mode_exactly(controller, soc0):
    from phev_marl.sim.simulate import summarize

    cyc = cycles.load("udds")
    full = simulate(controller, cyc, soc0, simulator=SIM)
    quick = simulate(controller, cyc, soc0, simulator=SIM, record="summary")
    assert quick.trace == {} and quick.single == full.single and quick.n_vehicles == full.n_vehicles
    _same_summaries(quick.summary, full.summary)
    socs = np.atleast_1d(soc0)
    _same_summaries(summarize(full.trace, socs, full.distance_km, VEH, VEH.dt_s), quick.summary)


def test_summary_mode_equals_recording_mode_on_the_parallel_kernel():
    cyc = cycles.load("wltc").segment(0, 300)
    soc0 = np.linspace(0.16, 0.84, K.PARALLEL_THRESHOLD + 3)
    for controller in (RandomController(3), LastStepController()):
        full = simulate(controller, cyc, soc0, simulator=SIM)
        _same_summaries(simulate(controller, cyc, soc0, simulator=SIM, record="summary").summary, full.summary)


def test_summary_is_the_step_order_sum_of_the_trace():
    """The accumulated summary against its definitions (docs/metrics.md) evaluated on the trace."""
    from phev_marl.sim.simulate import energy_residual_w, sequential_sum

    soc0 = np.array([0.2, 0.3, 0.6])
    res = simulate(RandomController(4), "us06", soc0, simulator=SIM, record="summary")
    tr = simulate(RandomController(4), "us06", soc0, simulator=SIM).trace
    dt = VEH.dt_s
    mode, flags = tr["mode"], tr["clamp_flags"].astype(np.int64)
    on = mode >= 1
    resid = energy_residual_w(tr)
    for i, s in enumerate(res.summary):
        assert s["fuel_g"] == sequential_sum(tr["fuel_rate_g_per_s"][:, i] * dt)
        assert s["loss_total_j"] == sequential_sum(tr["p_loss_w"][:, i] * dt)
        assert s["energy_residual_j"] == sequential_sum(resid[:, i]) * dt
        assert s["energy_residual_max_w"] == np.max(np.abs(resid[:, i]))
        assert s["shortfall_energy_j"] == sequential_sum(np.maximum(tr["p_dem_w"][:, i] - tr["p_wheel_w"][:, i], 0) * dt)
        assert s["soc_end"] == tr["soc"][-1, i]
        assert s["engine_starts"] == on[0, i] + np.sum(on[1:, i] & ~on[:-1, i])
        for name, m in zip(("ev", "series", "parallel"), range(3)):
            assert s[f"mode_share_{name}"] == np.mean(mode[:, i] == m)
        assert s["clamp_count"] == np.count_nonzero(flags[:, i] & ~K.B_MAP)
        for bit_name, bit in K.CLAMP_BITS.items():
            assert s[f"clamp_{bit_name}"] == np.count_nonzero(flags[:, i] & bit)
        assert s["map_range_count"] == s["clamp_map_range"]
        assert s["shortfall_steps"] == np.count_nonzero(tr["shortfall_nm"][:, i] > 1e-6)


def test_record_a_subset_of_fields():
    soc0 = np.array([0.25, 0.5])
    full = simulate(RandomController(5), "udds", soc0, simulator=SIM)
    names = ["fuel_rate_g_per_s", "u_mg2", "soc", "fuel_rate_g_per_s", "soc_start"]
    part = simulate(RandomController(5), "udds", soc0, simulator=SIM, record=names)
    assert list(part.trace) == ["fuel_rate_g_per_s", "u_mg2", "soc", "soc_start"]
    for name in part.trace:
        assert np.array_equal(part.trace[name], full.trace[name]), name
    _same_summaries(part.summary, full.summary)
    one = simulate(ThermostatController(), "udds", 0.3, simulator=SIM, record=("mode",))
    assert list(one.trace) == ["mode"] and one.trace["mode"].shape == (cycles.load("udds").n_steps,)
    assert simulate(ThermostatController(), "udds", 0.3, simulator=SIM, record=[]).trace == {}


@pytest.mark.parametrize("record, match", [
    ("everything", "record must be 'all', 'summary' or a sequence of names"),
    ("soc", "record must be 'all', 'summary'.*got 'soc'"),
    (["soc", "speed_kmh"], r"record must be .*unknown names \['speed_kmh'\]. Valid names: t_dem_nm"),
    (3, "record must be 'all', 'summary'.*got a int"),
    (None, "record must be 'all', 'summary'"),
])
def test_bad_record_values_name_the_parameter_and_the_choices(record, match):
    with pytest.raises(ValueError, match=match):
        simulate(ConstantController(), "udds", 0.3, simulator=SIM, record=record)


def test_summary_mode_stores_nothing_per_step():
    import tracemalloc

    udds, n = cycles.load("udds"), 512
    peaks = []
    for cyc in (udds.segment(0, 100), udds):
        simulate(ConstantController(), cyc, np.full(n, 0.3), simulator=SIM, record="summary")  # compiled
        tracemalloc.start()
        simulate(ConstantController(), cyc, np.full(n, 0.3), simulator=SIM, record="summary")
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    extra_steps = udds.n_steps - 100
    # The longer cycle's own arrays grow with its length; a quarter of one (T, N) field would not fit.
    assert peaks[1] - peaks[0] < extra_steps * n * 8 / 4, peaks


def test_bad_command_shapes_name_the_controller():
    with pytest.raises(ValueError, match=r"returned u_mg1 of shape \(3,\) at step 0; expected \(2,\)"):
        simulate(lambda obs: (np.zeros(3), np.ones(2)), "udds", np.array([0.3, 0.4]), simulator=SIM, record="summary")


def test_one_vehicle_and_a_batch_share_one_kernel_specialisation():
    """A lone (N_FIELDS, 1) column would be typed C-ordered by numba and compile the kernel a second time
    (about 7 s of a cold start); output_buffer(1) hands step_batch its two-column F-ordered base."""
    code = textwrap.dedent("""
        import numpy as np
        from phev_marl.sim import Simulator, kernel as K
        sim = Simulator()
        one = sim.step([10.0], [0.5], [0.6], [1.0], [0.3])
        many = sim.step([10.0] * 3, [0.5] * 3, [0.6] * 3, [1.0] * 3, [0.3] * 3)
        assert one.buffer.shape == (K.N_FIELDS, 1)
        assert np.array_equal(one.buffer[:, 0], many.buffer[:, 0])
        print(len(K._step_serial.signatures), K._step_serial.signatures[0][-1].layout)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ["1", "F"], res.stdout


def test_a_batch_of_cycles_drives_each_vehicle_as_alone() -> None:
    """simulate(ctrl, [c_0, ..., c_N-1], soc0 (N,)): vehicle i drives c_i from soc0[i], its trace and summary
    bit for bit those of driving c_i alone; cycles of other lengths, or a count that is not N, are refused."""
    names = ["learning_fixed", "learning[3,2,1,0]", "learning[1,3,0,2]"]
    soc0 = np.array([0.25, 0.3, 0.27])
    sim = Simulator(load_vehicle())
    batch = simulate(ThermostatController(), names, soc0, simulator=sim)
    assert batch.cycle_name == tuple(cycles.load(n).name for n in names)
    for i, name in enumerate(names):
        alone = simulate(ThermostatController(), name, np.array([soc0[i]]), simulator=sim)
        assert batch.summary[i] == alone.summary[0]
        assert batch.distance_km[i] == alone.distance_km
        for key, trace in alone.trace.items():
            np.testing.assert_array_equal(batch.trace[key][:, i], trace[:, 0], err_msg=key)
    with pytest.raises(ValueError, match=r"cycle\[1\] .* different time axes"):
        simulate(ThermostatController(), ["udds", "wltc"], np.array([0.28, 0.28]), simulator=sim)
    with pytest.raises(ValueError, match="one initial SoC per cycle"):
        simulate(ThermostatController(), names, np.array([0.28, 0.28]), simulator=sim)
    with pytest.raises(ValueError, match="one initial SoC per cycle"):
        simulate(ThermostatController(), names[:1], 0.28, simulator=sim)
