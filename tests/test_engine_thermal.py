"""The engine's thermal state: heat audit per step, the warm default bit for bit, warm-up, cool-down,
the cold friction fuel, the FTP-75 procedure and the errors."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from phev_marl import cycles
from phev_marl._data import data_root
from phev_marl.sim import Simulator, ThermostatController, load_vehicle, simulate
from phev_marl.sim import kernel as K
from phev_marl.sim.ftp import load_ftp75, simulate_ftp75, soak_temperature_c
from phev_marl.sim.params import EngineThermalParams
from phev_marl.sim.simulate import STANDARD_AMBIENT_C, engine_heat_residual_w

VEH = load_vehicle()
SIM = Simulator(VEH)
TH = VEH.engine_thermal


class RandomController:
    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def reset(self, n, cycle, vehicle):
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, obs):
        n = obs.soc.size
        return self.rng.uniform(-1.2, 1.2, n), self.rng.uniform(-1.2, 1.2, n)


def _heat_residual(tr: dict) -> np.ndarray:
    """Engine loss (fuel power - brake work) less exhaust, stored and rejected heat, rebuilt from the
    fuel rate, the shaft power and the temperatures (not from the kernel's own split)."""
    p_fuel = tr["fuel_rate_g_per_s"] * VEH.engine.fuel_lhv_j_per_g
    loss = p_fuel - tr["eng_torque_nm"] * tr["eng_speed_rad_per_s"]
    return loss - (tr["heat_exhaust_w"] + tr["heat_stored_w"] + tr["heat_rejected_w"])


@pytest.mark.parametrize("start_c", [-7.0, 25.0, 60.0, None])
@pytest.mark.parametrize("controller", [ThermostatController(u_gen=0.5), RandomController(3)],
                         ids=["thermostat", "random"])
def test_heat_closes_every_step(start_c, controller):
    """fuel energy = work + exhaust + heat stored + heat rejected, per step; the whole energy audit too."""
    res = simulate(controller, "udds", 0.3, simulator=SIM, initial_engine_temp_c=start_c)
    tr = res.trace
    scale = np.abs(tr["p_fuel_w"]) + 1.0
    assert np.all(np.abs(_heat_residual(tr)) <= 1e-9 * scale)
    assert np.all(np.abs(engine_heat_residual_w(tr)) <= 1e-9 * scale)      # the package's own check agrees
    # The stored heat is the temperature change of the thermal mass, step by step.
    t_start = np.concatenate([[TH.operating_temp_c if start_c is None else start_c], tr["eng_temp_c"][:-1]])
    np.testing.assert_allclose(tr["heat_stored_w"], (tr["eng_temp_c"] - t_start) * TH.heat_capacity_j_per_k / VEH.dt_s,
                               rtol=1e-12, atol=1e-6)
    # What enters the mass is block_heat_fraction of the loss while the engine runs, nothing in EV.
    on = tr["mode"] > 0
    q_in = tr["heat_stored_w"] + tr["heat_rejected_w"]
    np.testing.assert_allclose(q_in[on], TH.block_heat_fraction * tr["loss_eng_w"][on], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(q_in[~on], 0.0, atol=1e-6)
    # The kernel's global audit still closes (the cold friction fuel is part of fuel and engine loss).
    assert abs(res.summary["energy_residual_j"]) < 1e-6 * tr["p_fuel_w"].sum() + 1e-3
    # Never above the operating temperature unless started there, never below the ambient.
    if start_c is not None:
        assert np.all(tr["eng_temp_c"] <= max(start_c, TH.operating_temp_c) + 1e-12)
        assert np.all(tr["eng_temp_c"] >= min(start_c, STANDARD_AMBIENT_C) - 1e-12)


@pytest.mark.parametrize("cycle", ["udds", "hwfet"])
def test_warm_default_is_the_model_without_a_thermal_state(cycle):
    """The default (no initial temperature) holds the engine at its operating temperature: no cold fuel,
    no stored heat, and every other output is what the explicit warm start at the warm ambient gives."""
    ctrl = RandomController(5)
    warm = simulate(ctrl, cycle, 0.3, simulator=SIM)
    tr = warm.trace
    assert np.all(tr["eng_temp_c"] == TH.operating_temp_c)
    assert np.all(tr["fuel_cold_g_per_s"] == 0.0)
    assert np.all(tr["heat_stored_w"] == 0.0)
    held = simulate(ctrl, cycle, 0.3, simulator=SIM, initial_engine_temp_c=TH.operating_temp_c,
                    ambient_temp_c=TH.operating_temp_c)
    for name in K.FIELDS:
        np.testing.assert_array_equal(held.trace[name], tr[name], err_msg=name)
    assert held.summary == warm.summary


def test_warm_engine_fuel_is_untouched_by_the_thermal_model():
    """At or above the operating temperature the fuel is the map's exactly (a warm start in a cold
    ambient cools while off; until it falls below the operating temperature nothing changes)."""
    sim = Simulator(VEH)
    args = ([10.0] * 3, [0.5] * 3, [0.6] * 3, [1.0] * 3, [0.3] * 3)
    base = sim.step(*args).as_dict()
    hot = sim.step(*args, eng_temp_c=[TH.operating_temp_c, 95.0, 120.0], ambient_temp_c=[-20.0]).as_dict()
    for name in K.FIELDS[:K.F_FUEL_COLD_G_PER_S]:
        np.testing.assert_array_equal(hot[name], base[name], err_msg=name)
    assert np.all(hot["fuel_cold_g_per_s"] == 0.0)


def test_cold_engine_burns_the_friction_fuel_of_its_temperature():
    """Extra fuel = (k(T) - 1) x the map's zero-load fuel at the engine speed; the operating point and
    the battery do not change; colder costs more."""
    temps = np.array([-7.0, 25.0, 57.5, 89.0, 90.0])
    n = temps.size
    out = SIM.step([10.0] * n, [0.5] * n, [0.6] * n, [1.0] * n, [0.3] * n, eng_temp_c=temps, ambient_temp_c=[25.0])
    d = out.as_dict()
    warm = SIM.step([10.0], [0.5], [0.6], [1.0], [0.3]).as_dict(0)
    fm = VEH.engine.fuel_map
    f0 = K.interp2(fm.x, fm.y, fm.z, warm["eng_speed_rad_per_s"], 0.0)[0]
    expected = (TH.friction_multiplier(temps) - 1.0) * f0
    np.testing.assert_allclose(d["fuel_cold_g_per_s"], expected, rtol=1e-12)
    np.testing.assert_allclose(d["fuel_rate_g_per_s"], warm["fuel_rate_g_per_s"] + expected, rtol=1e-12)
    for name in ("eng_torque_nm", "eng_speed_rad_per_s", "p_batt_w", "soc", "loss_mg1_w"):
        np.testing.assert_array_equal(d[name], warm[name], err_msg=name)
    assert np.all(np.diff(d["fuel_cold_g_per_s"]) < 0) and d["fuel_cold_g_per_s"][-1] == 0.0
    assert TH.friction_multiplier(TH.cold_reference_temp_c) == pytest.approx(TH.cold_friction_multiplier)
    assert TH.friction_multiplier(TH.operating_temp_c) == 1.0


def test_engine_off_cools_towards_the_ambient_and_a_running_engine_warms_to_the_thermostat():
    n = 3
    temps = np.array([80.0, 25.0, 90.0])
    ev = SIM.step([10.0] * n, [0.0] * n, [0.0] * n, [1.0] * n, [0.3] * n, eng_temp_c=temps, ambient_temp_c=[25.0])
    g_dt_c = TH.conductance_w_per_k * VEH.dt_s / TH.heat_capacity_j_per_k
    np.testing.assert_allclose(ev.eng_temp_c, temps - g_dt_c * (temps - 25.0), rtol=1e-14)
    np.testing.assert_allclose(ev.heat_rejected_w, TH.conductance_w_per_k * (temps - 25.0), rtol=1e-9, atol=1e-9)
    # Running hard from cold: the temperature rises to the thermostat's and stays there.
    temp = np.array([25.0])
    for _ in range(4000):
        out = SIM.step([0.0], [0.0], [0.6], [1.0], [0.5], eng_temp_c=temp, ambient_temp_c=[25.0])
        temp = out.eng_temp_c.copy()
    assert temp[0] == TH.operating_temp_c
    assert out.fuel_cold_g_per_s[0] == 0.0
    assert out.heat_rejected_w[0] == pytest.approx(TH.block_heat_fraction * out.loss_eng_w[0], rel=1e-9)


def test_a_batch_with_temperatures_equals_single_runs():
    temps = np.array([-7.0, 25.0, 70.0])
    batch = simulate(RandomController(7), "udds", np.full(3, 0.3), simulator=SIM, initial_engine_temp_c=temps)
    # The random controller draws for all vehicles from one stream: replay each vehicle's commands alone.
    rng_cmds = batch.trace["u_mg1"], batch.trace["u_mg2"]

    class Replay:
        def __init__(self, i):
            self.i = i

        def __call__(self, obs):
            return rng_cmds[0][obs.step, self.i:self.i + 1], rng_cmds[1][obs.step, self.i:self.i + 1]

    for i, t in enumerate(temps):
        one = simulate(Replay(i), "udds", 0.3, simulator=SIM, initial_engine_temp_c=float(t))
        for name in ("fuel_rate_g_per_s", "eng_temp_c", "heat_stored_w", "soc"):
            np.testing.assert_array_equal(one.trace[name], batch.trace[name][:, i], err_msg=name)


def test_cold_start_costs_fuel_on_udds():
    warm = simulate(ThermostatController(), "udds", 0.3, simulator=SIM, record="summary").summary
    cold = simulate(ThermostatController(), "udds", 0.3, simulator=SIM, record="summary",
                    initial_engine_temp_c=25.0).summary
    freezing = simulate(ThermostatController(), "udds", 0.3, simulator=SIM, record="summary",
                        initial_engine_temp_c=-7.0, ambient_temp_c=-7.0).summary
    assert warm["fuel_g"] < cold["fuel_g"] < freezing["fuel_g"]
    assert cold["soc_end"] == warm["soc_end"]          # the battery does not see the cold friction


def test_thermal_options_are_checked():
    with pytest.raises(ValueError, match="ambient_temp_c needs initial_engine_temp_c"):
        simulate(ThermostatController(), "udds", 0.3, simulator=SIM, ambient_temp_c=10.0)
    with pytest.raises(ValueError, match="initial_engine_temp_c must be a finite temperature"):
        simulate(ThermostatController(), "udds", 0.3, simulator=SIM, initial_engine_temp_c=float("nan"))
    with pytest.raises(ValueError, match=r"one value per vehicle \(2\)"):
        simulate(ThermostatController(), "udds", np.array([0.3, 0.3]), simulator=SIM, initial_engine_temp_c=[1.0, 2, 3])
    with pytest.raises(ValueError, match="eng_temp_c and ambient_temp_c go together"):
        SIM.step([1.0], [0.0], [0.0], [1.0], [0.3], eng_temp_c=[20.0])
    with pytest.raises(ValueError, match="engine_thermal.block_heat_fraction must lie in"):
        EngineThermalParams(block_heat_fraction=1.5)
    with pytest.raises(ValueError, match="cold_friction_multiplier must be >= 1"):
        EngineThermalParams(cold_friction_multiplier=0.9)
    with pytest.raises(ValueError, match="cold_reference_temp_c"):
        EngineThermalParams(cold_reference_temp_c=95.0)


def test_vehicle_file_section_is_optional_and_read(tmp_path):
    assert VEH.engine_thermal == EngineThermalParams()        # the shipped values are the defaults
    assert load_vehicle("immd_phev_paper").engine_thermal == EngineThermalParams()   # a file without the section
    text = open(VEH.provenance["file"]).read()
    start = text.index("[engine_thermal]")
    end = text.index("\n[", start + 1) if "\n[" in text[start + 1:] else len(text)
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "components").symlink_to(data_root() / "components")
    p = tmp_path / "vehicles" / "car.toml"
    p.write_text(text[:start] + "[engine_thermal]\nheat_capacity_j_per_k = 90e3\n" + text[end:], encoding="utf-8")
    veh = load_vehicle(p)
    assert veh.engine_thermal == EngineThermalParams(heat_capacity_j_per_k=90e3)
    assert Simulator(veh).kp.sc[K.S_ENG_HEAT_CAPACITY_PER_DT] == 90e3 / VEH.dt_s
    p.write_text(text[:start] + "[engine_thermal]\nheat_capacity = 90e3\n" + text[end:], encoding="utf-8")
    with pytest.raises(ValueError, match="heat_capacity"):
        load_vehicle(p)


def test_ftp75_schedule_is_udds_then_its_first_505_s():
    ftp, udds = load_ftp75(), cycles.load("udds")
    assert ftp.n_steps == 1874 and ftp.distance_km == pytest.approx(17.77, abs=0.01)   # 11.04 mi
    np.testing.assert_array_equal(ftp.speed_mps[:1370], udds.speed_mps)
    np.testing.assert_array_equal(ftp.speed_mps[1369:], udds.speed_mps[:506])


def test_ftp75_bags_and_weighting():
    from phev_marl.control import RuleBasedController

    warm = simulate_ftp75(RuleBasedController, 0.28, simulator=SIM, initial_engine_temp_c=None)
    cold = simulate_ftp75(RuleBasedController, 0.28, simulator=SIM)
    udds = simulate(RuleBasedController(), "udds", 0.28, simulator=SIM).summary
    # The warm test's first drive is the plain UDDS.
    b = warm.bags
    assert b["bag1"]["fuel_total_g"] + b["bag2"]["fuel_total_g"] == pytest.approx(udds["fuel_total_g"], rel=1e-12)
    assert warm.summary["fuel_cold_udds_l_per_100km"] == pytest.approx(udds["fuel_total_corrected_l_per_100km"],
                                                                      rel=1e-9)
    # The EPA weighting of per-distance fuel.
    def per_km(res, *names):
        bags = [res.bags[n] for n in names]
        return sum(b["fuel_total_corrected_g"] for b in bags) / sum(b["distance_km"] for b in bags)
    g_km = 0.43 * per_km(cold, "bag1", "bag2") + 0.57 * per_km(cold, "bag3", "bag2")
    rho = VEH.engine.fuel_density_kg_per_l
    assert cold.summary["fuel_city_l_per_100km"] == pytest.approx(g_km * 100 / (rho * 1000), rel=1e-12)
    # Cold costs fuel; the soak cools the engine by the kernel's own step; bag 3 starts from there.
    assert cold.summary["fuel_city_l_per_100km"] > warm.summary["fuel_city_l_per_100km"]
    assert cold.summary["cold_fuel_g"] > 0.0 and warm.summary["cold_fuel_g"] == 0.0
    t_end = cold.bags["bag2"]["eng_temp_end_c"]
    assert cold.summary["eng_temp_after_soak_c"] == soak_temperature_c(VEH, t_end, 25.0, 600.0) < t_end
    assert cold.summary["soak_heat_rejected_j"] == pytest.approx(
        (t_end - cold.summary["eng_temp_after_soak_c"]) * TH.heat_capacity_j_per_k)
    with pytest.raises(ValueError, match="controller_factory must make a controller"):
        simulate_ftp75(RuleBasedController(), 0.28, simulator=SIM)
    with pytest.raises(ValueError, match="ambient_temp_c needs initial_engine_temp_c"):
        simulate_ftp75(RuleBasedController, 0.28, simulator=SIM, initial_engine_temp_c=None, ambient_temp_c=5.0)
    with pytest.raises(ValueError, match="soak_s must be >= 0"):
        simulate_ftp75(RuleBasedController, 0.28, simulator=SIM, soak_s=-1.0)


def test_parallel_loop_with_temperatures_equals_the_serial_one():
    """From PARALLEL_THRESHOLD vehicles on the kernel runs the prange loop: the same floats as the serial
    loop over the same vehicles in small batches."""
    n = K.PARALLEL_THRESHOLD + 76
    rng = np.random.default_rng(11)
    v, a = rng.uniform(0, 30, n), rng.uniform(-2, 2, n)
    u1, u2, soc = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0.2, 0.8, n)
    temps, amb = rng.uniform(-20, 110, n), rng.uniform(-20, 40, n)
    whole = SIM.step(v, a, u1, u2, soc, eng_temp_c=temps, ambient_temp_c=amb).as_dict()
    for lo in range(0, n, 200):
        s = slice(lo, min(lo + 200, n))
        part = SIM.step(v[s], a[s], u1[s], u2[s], soc[s], eng_temp_c=temps[s], ambient_temp_c=amb[s]).as_dict()
        for name in K.FIELDS:
            np.testing.assert_array_equal(part[name], whole[name][s], err_msg=name)


def test_temperatures_use_the_kernels_one_specialisation():
    """The warm default (a view of sc) and a caller's temperatures have the same array type: numba
    compiles the kernel once."""
    code = textwrap.dedent("""
        import numpy as np
        from phev_marl.sim import Simulator, ThermostatController, simulate, kernel as K
        sim = Simulator()
        sim.step([10.0], [0.5], [0.6], [1.0], [0.3])
        sim.step([10.0] * 3, [0.5] * 3, [0.6] * 3, [1.0] * 3, [0.3] * 3, eng_temp_c=[20.0, 30, 40],
                 ambient_temp_c=[20.0])
        simulate(ThermostatController(), "udds", 0.3, simulator=sim, initial_engine_temp_c=20.0, record="summary")
        print(len(K._step_serial.signatures))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ["1"], res.stdout
