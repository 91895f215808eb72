"""Component plausibility: masked maps, spin losses, speed range, start cost, auxiliary load.

Properties, not golden values: no reachable operating point is more efficient than its map's best node
inside the machine's envelope; the zero-torque loss of MG1 and MG2 is exactly the documented spin-loss
model; the reference car reaches its documented top speed and reports, not extrapolates, beyond it.
"""

from __future__ import annotations

import numpy as np
import pytest

from phev_marl.sim import Simulator, StepOutput, load_vehicle
from phev_marl.sim import kernel as K

VEH = load_vehicle()
SIM = Simulator(VEH)
# A reachable point's efficiency may exceed the best node's by the interpolation of the spin model
# (the kernel evaluates c1 w + c2 w^2 exactly, the nodes' chord lies above it): < 1e-7 here.
ETA_TOL = 1e-6


def _engine_peak_inside_envelope() -> float:
    fm, wot = VEH.engine.fuel_map, VEH.engine.max_torque
    w, t = np.meshgrid(fm.x, fm.y, indexing="ij")
    inside = (t > 0) & (t <= np.interp(fm.x, wot.x, wot.y)[:, None] * (1 + 1e-9))
    eta = np.where(inside, w * t / np.maximum(fm.z * VEH.engine.fuel_lhv_j_per_g, 1e-300), 0.0)
    return float(eta.max())


def _machine_peaks_inside_envelope(m) -> tuple[float, float]:
    """(best motoring, best generating) efficiency over the map's nodes inside the envelope."""
    lm = m.loss_map
    w, t = np.meshgrid(lm.x, lm.y, indexing="ij")
    inside = (w > 0) & (t > 0) & (t <= np.interp(lm.x, m.max_torque.x, m.max_torque.y)[:, None] * (1 + 1e-9))
    loss = lm.z + m.spin_loss_w(w)
    p = w * t
    with np.errstate(divide="ignore", invalid="ignore"):
        motoring = np.where(inside, p / (p + loss), 0.0)
        generating = np.where(inside, (p - loss) / np.where(p > 0, p, 1.0), -np.inf)
    return float(motoring.max()), float(generating.max())


def _random_points(n: int, seed: int):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, VEH.max_vehicle_speed_mps, n)
    a = rng.uniform(-3.0, 3.0, n)
    u1 = rng.uniform(-1.0, 1.0, n)
    u2 = rng.uniform(-1.0, 1.0, n)
    bat = VEH.battery
    soc = rng.uniform(bat.soc_min + 0.01, bat.soc_max - 0.01, n)
    return v, a, u1, u2, soc


def test_engine_map_masked_above_full_load():
    fm, wot = VEH.engine.fuel_map, VEH.engine.max_torque
    peak = _engine_peak_inside_envelope()
    assert peak == pytest.approx(0.385, abs=0.001)           # the source's 38.5 % (data/README.md)
    w, t = np.meshgrid(fm.x, fm.y, indexing="ij")
    with np.errstate(divide="ignore", invalid="ignore"):
        eta_all = np.where(t > 0, w * t / (fm.z * VEH.engine.fuel_lhv_j_per_g), 0.0)
    assert eta_all.max() <= peak + 1e-12                      # no node, inside or out, beats the envelope's best
    assert VEH.provenance["engine"]["nodes_above_full_load_masked"] > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_no_reachable_point_beats_the_envelope_peak(seed):
    """A dense random sample of commands, speeds, accelerations and SoC through the kernel."""
    n = 100_000
    v, a, u1, u2, soc = _random_points(n, seed)
    out = SIM.step(v, a, u1, u2, soc)
    eng_peak = _engine_peak_inside_envelope()
    on = out.fuel_rate_g_per_s > 0
    eta_eng = out.p_eng_w[on] / out.p_fuel_w[on]
    assert on.sum() > n // 4
    assert eta_eng.max() <= eng_peak + ETA_TOL
    for m, speed, torque, p_elec in ((VEH.mg2, out.mg2_speed_rad_per_s, out.mg2_torque_nm, out.p_mg2_elec_w),
                                     (VEH.mg1, out.mg1_speed_rad_per_s, -out.mg1_torque_nm, out.p_mg1_elec_w)):
        mot_peak, gen_peak = _machine_peaks_inside_envelope(m)
        p_mech = speed * torque                 # > 0 motoring (mechanical power out of the machine)
        motoring = p_mech > 1.0
        generating = p_mech < -1.0
        assert motoring.sum() > 100 and generating.sum() > 100, m.name
        assert (p_mech[motoring] / p_elec[motoring]).max() <= mot_peak + ETA_TOL, m.name
        assert (p_elec[generating] / p_mech[generating]).max() <= gen_peak + ETA_TOL, m.name


def test_machine_maps_hold_only_the_torque_dependent_loss():
    for m in (VEH.mg1, VEH.mg2):
        assert np.all(m.loss_map.z[:, 0] == 0.0), m.name
        assert np.all(m.loss_map.z >= 0.0), m.name
        prov = VEH.provenance[m.name]
        assert prov["nodes_outside_envelope_masked"] > 0


def test_zero_torque_loss_is_the_documented_spin_model():
    """Parallel mode with u_mg1 = u_mg2 = 0: both machines spin with exactly zero torque."""
    v = np.linspace(70.0, 140.0, 36) / 3.6
    n = v.size
    out = SIM.step(v, np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.5))
    assert np.all(out.mode == K.MODE_PARALLEL)
    assert np.all(out.mg1_torque_nm == 0.0) and np.all(out.mg2_torque_nm == 0.0)
    np.testing.assert_allclose(out.loss_mg2_w, VEH.mg2.spin_loss_w(out.mg2_speed_rad_per_s), rtol=1e-12)
    np.testing.assert_allclose(out.loss_mg1_w, VEH.mg1.spin_loss_w(out.mg1_speed_rad_per_s), rtol=1e-12)


def test_spin_model_documented_values():
    """The figures in docs/model.md and the vehicle file: 0, 5000 and 10 000 rpm."""
    rpm = np.array([0.0, 5000.0, 10000.0])
    w = rpm * 2 * np.pi / 60
    np.testing.assert_allclose(VEH.mg1.spin_loss_w(w), [0.0, 280.0, 800.0], rtol=1e-12)
    np.testing.assert_allclose(VEH.mg2.spin_loss_w(w), [0.0, 350.0, 1000.0], rtol=1e-12)


def test_spin_parameters_are_checked():
    import dataclasses

    with pytest.raises(ValueError, match="mg2.spin_loss_quadratic_fraction"):
        dataclasses.replace(VEH.mg2, spin_loss_quadratic_fraction=1.5)
    with pytest.raises(ValueError, match="mg1.spin_loss_at_ref_speed_w"):
        dataclasses.replace(VEH.mg1, spin_loss_at_ref_speed_w=-1.0)
    with pytest.raises(ValueError, match="mg1.spin_loss_ref_speed_rad_per_s"):
        dataclasses.replace(VEH.mg1, spin_loss_ref_speed_rad_per_s=0.0)


def test_step_output_buffer_still_vehicle_major():
    out = StepOutput(3)
    assert out.buffer.shape == (K.N_FIELDS, 3)


# ------------------------------------------------------------------------------------ speed range
def _constant_speed_cycle(speed_kmh: float, seconds: int = 60):
    from phev_marl.cycles import DriveCycle

    return DriveCycle(f"const_{speed_kmh:g}kmh", np.arange(seconds + 1.0), np.full(seconds + 1, speed_kmh / 3.6))


@pytest.mark.parametrize("controller", ["ev", "rule"])
def test_reaches_documented_top_speed_within_every_speed_range(controller):
    from phev_marl.control import RuleBasedController
    from phev_marl.sim import ConstantController, simulate

    v_top_kmh = VEH.driveline.top_speed_mps * 3.6
    assert v_top_kmh == pytest.approx(180.0)
    ctrl = ConstantController(0.0, 1.0) if controller == "ev" else RuleBasedController()
    res = simulate(ctrl, _constant_speed_cycle(v_top_kmh), 0.6)
    s, tr = res.summary, res.trace
    assert s["shortfall_steps"] == 0 and s["shortfall_energy_j"] == 0.0
    assert s["over_speed_steps"] == 0 and s["map_range_count"] == 0
    assert tr["mg2_speed_rad_per_s"].max() <= VEH.mg2.max_speed_rad_per_s
    assert tr["mg1_speed_rad_per_s"].max() <= VEH.mg1.max_speed_rad_per_s
    assert tr["eng_speed_rad_per_s"].max() <= VEH.engine.max_speed_rad_per_s


def test_beyond_top_speed_is_a_reported_shortfall_and_over_speed():
    from phev_marl.sim import ConstantController, simulate

    cyc = _constant_speed_cycle(VEH.driveline.top_speed_mps * 3.6 + 10.0)
    for u1, u2 in ((0.0, 1.0), (0.5, 1.0), (0.0, 0.0)):        # EV, series, parallel requests
        res = simulate(ConstantController(u1, u2), cyc, 0.6)
        s, tr = res.summary, res.trace
        assert s["over_speed_steps"] == cyc.n_steps
        assert s["shortfall_steps"] == cyc.n_steps
        np.testing.assert_array_equal(tr["shortfall_nm"], tr["t_dem_nm"])   # no traction at all
        np.testing.assert_array_equal(tr["mg2_torque_nm"], 0.0)
        np.testing.assert_array_equal(tr["clutch_closed"], 0.0)
        assert s["shortfall_energy_j"] == pytest.approx(float(np.sum(tr["p_dem_w"])), rel=1e-12)
        assert np.all(tr["clamp_flags"].astype(int) & K.B_OVERSPEED)
        assert abs(s["energy_residual_j"]) < 1e-6


def test_gearing_below_top_speed_is_rejected():
    import dataclasses

    from phev_marl.sim import Vehicle  # noqa: F401

    with pytest.raises(ValueError, match="driveline.mg2_to_wheel_ratio"):
        dataclasses.replace(VEH, driveline=dataclasses.replace(VEH.driveline, mg2_to_wheel_ratio=8.5))


# ------------------------------------------------------------------------------- interventions
def test_battery_limiter_is_an_intervention_of_its_size():
    """A command that breaks the discharge cap: the limiter moves P_batt to the cap; clamp_change_w says by how much."""
    v, a = np.array([25.0]), np.array([2.5])
    free = SIM.step(v, a, [0.0], [1.0], [0.5])
    p_req = float(free.p_batt_w[0])
    veh = VEH
    import dataclasses

    cap = 0.5 * p_req
    tight = dataclasses.replace(veh, battery=dataclasses.replace(veh.battery, max_discharge_power_w=cap))
    out = Simulator(tight).step(v, a, [0.0], [1.0], [0.5])
    assert int(out.clamp_flags[0]) & K.B_BATT
    assert out.p_batt_w[0] <= cap
    assert out.clamp_change_w[0] == pytest.approx(p_req - out.p_batt_w[0], rel=1e-12)


def test_ecms_and_dp_leave_the_limits_alone_when_they_can():
    """Tied candidates (u_mg2 = -1 with the clutch blocked reaches the same point as u_mg2 = 1) are broken
    towards the unclamped one: no interventions on UDDS's first 300 s, where nothing needs limiting."""
    from phev_marl.control import DPConfig, ECMSController, solve_dp
    from phev_marl.cycles import load
    from phev_marl.sim import simulate

    cyc = load("udds").segment(0, 300)
    s = simulate(ECMSController(2.7), cyc, 0.3).summary
    assert s["intervention_steps"] == 0 and s["adjustment_steps"] == 0
    d = solve_dp(cyc, 0.3, DPConfig(soc_step=1e-3, n_u1=11, n_u2=11)).summary
    assert d["intervention_steps"] == 0


# ------------------------------------------------------------------------------ engine starts
def test_dp_with_engine_state_prices_starts_exactly():
    """DP with the engine on/off state minimises map fuel + start fuel: its total is at or below the total
    of the DP that ignores starts (replayed with them charged), and it starts the engine less often."""
    import dataclasses

    from phev_marl.control import DPConfig, solve_dp
    from phev_marl.cycles import load

    cyc = load("wltc").segment(0, 600)
    cfg = DPConfig(soc_step=5e-4, n_u1=11, n_u2=11)
    free = dataclasses.replace(VEH, engine=dataclasses.replace(VEH.engine, start_fuel_g=0.0))
    naive = solve_dp(cyc, 0.3, cfg, vehicle=free)
    # the naive sequence, replayed on the vehicle with start costs
    from phev_marl.control import from_actions
    from phev_marl.sim import simulate

    naive_total = simulate(from_actions(naive.u_mg1, naive.u_mg2), cyc, 0.3, simulator=SIM).summary
    aware = solve_dp(cyc, 0.3, cfg, simulator=SIM)
    assert aware.constraint_met
    assert aware.summary["fuel_total_g"] <= naive_total["fuel_total_g"] + 1e-6
    assert aware.summary["engine_starts"] <= naive_total["engine_starts"]
    assert aware.objective_replay_g == aware.summary["fuel_total_g"]
    assert aware.objective_pred_g == pytest.approx(aware.objective_replay_g, rel=1e-2)   # coarse grid


def test_start_fuel_and_aux_load_are_checked_and_documented():
    import dataclasses

    assert VEH.engine.start_fuel_g == pytest.approx(0.88)
    assert VEH.battery.aux_power_w == pytest.approx(750.0)        # calibrated (docs/model.md, "Low-load figures")
    assert load_vehicle("immd_phev_ocv").battery.aux_power_w == VEH.battery.aux_power_w   # the same car
    with pytest.raises(ValueError, match="engine.start_fuel_g"):
        dataclasses.replace(VEH.engine, start_fuel_g=-0.1)
    with pytest.raises(ValueError, match="battery.aux_power_w"):
        dataclasses.replace(VEH.battery, aux_power_w=float("nan"))


# ---------------------------------------------------------------------------- SoC-dependent OCV
def test_ocv_option_closes_energy_and_holds_the_window():
    from phev_marl.sim import ThermostatController, simulate
    from phev_marl.sim.simulate import energy_residual_w

    veh = load_vehicle("immd_phev_ocv")
    bat = veh.battery
    cell = np.genfromtxt(__import__("phev_marl._data", fromlist=["x"]).data_root() / "components"
                         / "ocv_lg_m50_nmc811_chen2020.csv", delimiter=",", skip_header=1)
    np.testing.assert_allclose(bat.ocv_v(cell[:, 0]), 95 * cell[:, 1], rtol=1e-12)
    assert bat.energy_kwh == pytest.approx(19.05, abs=0.01)
    for cyc, soc0 in (("us06", 0.2), ("udds", 0.6)):
        res = simulate(ThermostatController(), cyc, soc0, vehicle=veh)
        tr = res.trace
        resid = energy_residual_w(tr)
        assert np.max(np.abs(resid)) < 1e-6 * np.max(np.abs(tr["p_fuel_w"]) + 1.0)
        # the cells' power is OCV(SoC at the step's start) x current
        np.testing.assert_allclose(tr["p_batt_internal_w"], bat.ocv_v(tr["soc_start"]) * tr["batt_current_a"],
                                   rtol=1e-12, atol=1e-9)
        assert tr["soc"].min() >= bat.soc_min and tr["soc"].max() <= bat.soc_max


def test_ocv_energy_change_integrates_the_curve():
    from phev_marl.sim.metrics import battery_energy_change_j

    veh = load_vehicle("immd_phev_ocv")
    bat = veh.battery
    s = np.linspace(0.25, 0.30, 20001)
    numeric = np.sum(0.5 * (bat.ocv_v(s[1:]) + bat.ocv_v(s[:-1])) * np.diff(s)) * bat.capacity_c
    assert battery_energy_change_j(0.30, 0.25, veh) == pytest.approx(numeric, rel=1e-9)
    assert battery_energy_change_j(0.25, 0.25, veh) == 0.0
    assert battery_energy_change_j(0.3, 0.29, VEH) == pytest.approx(0.01 * VEH.battery.capacity_c * 350.0)


def test_paper_preset_is_the_papers_battery():
    paper = load_vehicle("immd_phev_paper")
    assert paper.battery.open_circuit_voltage_curve is None
    assert paper.battery.open_circuit_voltage_v == 350.0
    assert paper.battery.aux_power_w == 0.0 and paper.engine.start_fuel_g == 0.0
    assert VEH.battery.open_circuit_voltage_curve is None     # the default vehicle: constant OCV (docs/model.md)


def test_ocv_curve_and_constant_are_exclusive(tmp_path):
    from phev_marl._data import data_root

    src = (data_root() / "vehicles" / "immd_phev_ocv.toml").read_text()
    (tmp_path / "components").mkdir()
    for f in (data_root() / "components").iterdir():
        (tmp_path / "components" / f.name).write_bytes(f.read_bytes())
    (tmp_path / "vehicles").mkdir()
    bad = tmp_path / "vehicles" / "both.toml"
    bad.write_text(src.replace("cells_in_series = 95", "cells_in_series = 95\nopen_circuit_voltage_v = 350.0"))
    with pytest.raises(ValueError, match="both given"):
        load_vehicle(bad)
