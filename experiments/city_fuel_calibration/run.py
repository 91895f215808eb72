"""City fuel calibration: the low-load figures against public data, and what a calibration inside
their plausible ranges gives on the cold FTP-75 and on HWFET (README.md beside this file).

Runs against the installed package (or ``PYTHONPATH=<checkout>``); changes no default of the package:
every variant is a copy of the reference car with some figures replaced.

    python experiments/city_fuel_calibration/run.py            # both parts, about a minute
    python experiments/city_fuel_calibration/run.py figures    # only the low-load figures
    python experiments/city_fuel_calibration/run.py calibration  # only the calibration table
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from phev_marl.control import RuleBasedController
from phev_marl.control.ecms import AdaptiveECMSController
from phev_marl.sim import Map2D, Simulator, load_vehicle, simulate
from phev_marl.sim import kernel as K
from phev_marl.sim.ftp import simulate_ftp75
from phev_marl.sim.params import RPM_PER_RAD_PER_S

# The published results of the reference car (US EPA 2022 Test Car List, test vehicle DJC21C config 1,
# Tier 2 certification gasoline; 235.215 / mpg = L/100 km): FTP 70.9 mpg, HWFE 70.5 mpg.
PUBLISHED_L_PER_100KM = {"ftp75_city": 235.215 / 70.9, "hwfet": 235.215 / 70.5}
SOC0 = 0.28
CONTROLLERS = {"rule": RuleBasedController, "aecms": AdaptiveECMSController}


def machine_efficiency(veh, machine, power_w: float, speed_rpm: float) -> float:
    """Motoring efficiency (mechanical out / electric in) of ``machine`` at a shaft power and speed."""
    w = speed_rpm / RPM_PER_RAD_PER_S
    t = power_w / w
    loss = K.interp2(machine.loss_map.x, machine.loss_map.y, machine.loss_map.z, w, t)[0] + float(
        machine.spin_loss_w(w))
    return power_w / (power_w + loss)


def engine_line_efficiency(veh, power_w: float) -> float:
    """Brake efficiency of the engine on its optimal operating line at ``power_w`` (the series mode)."""
    e = veh.engine
    w = K.interp1(e.optimal_line.x, e.optimal_line.y, power_w)[0]
    fuel = K.interp2(e.fuel_map.x, e.fuel_map.y, e.fuel_map.z, w, power_w / w)[0]
    return power_w / (fuel * e.fuel_lhv_j_per_g)


def low_load_figures() -> None:
    veh = load_vehicle()
    rated_e = 107e3
    print("engine on its optimal line, brake efficiency by share of rated power (107 kW)")
    print("  FASTSim 2016 Prius (fc_eff_map over fc_pwr_out_perc): 4 % 0.33, 6 % 0.355, 10 % 0.37, 14-20 % 0.38")
    for share in (0.04, 0.06, 0.10, 0.14, 0.20, 0.40):
        print(f"  {share:4.0%}  {share * rated_e / 1e3:5.1f} kW  {engine_line_efficiency(veh, share * rated_e):.3f}")
    print("MG2 motoring efficiency (machine only in the model) by share of rated power (135 kW)")
    print("  FASTSim 2016 Prius motor + inverter (mc_eff_map over mc_pwr_out_perc): 2 % 0.85, 4 % 0.87, "
          "6 % 0.89, 10 % 0.91, 20 % 0.93")
    for share in (0.02, 0.04, 0.06, 0.10, 0.20):
        effs = [machine_efficiency(veh, veh.mg2, share * 135e3, n) for n in (2000.0, 4000.0, 6000.0)]
        print(f"  {share:4.0%}  {share * 135:5.1f} kW  2000/4000/6000 rpm: " + " / ".join(f"{x:.3f}" for x in effs))
    print("  the same with the machines' losses (map and spin) x 2 and x 3, at 4000 rpm:")
    for factor in (2.0, 3.0):
        m = variant(veh, machine_loss_factor=factor).mg2
        effs = [machine_efficiency(veh, m, share * 135e3, 4000.0) for share in (0.02, 0.04, 0.06, 0.10, 0.20, 0.40)]
        print(f"  x {factor:g}: 2/4/6/10/20/40 %: " + " / ".join(f"{x:.3f}" for x in effs))
    uqm_rpm, uqm = _uqm_row(3000.0)
    print(f"  ADVISOR UQM PM100 motor + inverter (shipped, manufacturer data), {uqm_rpm:.0f} rpm, by torque: "
          + ", ".join(f"{t:.0f} N m ({t * uqm_rpm / RPM_PER_RAD_PER_S / 1e3:.1f} kW) {e:.3f}" for t, e in uqm[:4]))


def _uqm_row(rpm: float):
    """The shipped ADVISOR UQM PM100 efficiency map (motor + inverter) at its grid speed nearest ``rpm``:
    (speed, [(torque, efficiency), ...]) over the torques above zero (its 0 N m column is a placeholder)."""
    import csv

    from phev_marl._data import data_root

    with open(data_root() / "components" / "mg_advisor_uqm_pm100_efficiency.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    torques = [float(c) for c in rows[0][1:]]
    speeds = np.array([float(r[0]) for r in rows[1:]])
    i = int(np.argmin(np.abs(speeds - rpm)))
    row = rows[1 + i][1:]
    return speeds[i], [(t, float(c)) for t, c in zip(torques, row) if c.strip() and t > 0]


def variant(veh, aux_w=None, start_g=None, machine_loss_factor=None, fuel_factor=None, friction=None,
            heat_capacity=None, block_fraction=None):
    """A copy of ``veh`` with the named figures replaced (None: kept)."""
    bat, eng, th, mg1, mg2 = veh.battery, veh.engine, veh.engine_thermal, veh.mg1, veh.mg2
    if aux_w is not None:
        bat = dataclasses.replace(bat, aux_power_w=aux_w)
    if start_g is not None:
        eng = dataclasses.replace(eng, start_fuel_g=start_g)
    if fuel_factor is not None:
        m = eng.fuel_map
        eng = dataclasses.replace(eng, fuel_map=Map2D(m.x, m.y, m.z * fuel_factor, name=m.name))
    if machine_loss_factor is not None:   # both parts of MG1's and MG2's loss: the map's and the spin model's
        f = machine_loss_factor
        mg1, mg2 = (dataclasses.replace(m, loss_map=Map2D(m.loss_map.x, m.loss_map.y, m.loss_map.z * f,
                                                          name=m.loss_map.name),
                                        spin_loss_at_ref_speed_w=m.spin_loss_at_ref_speed_w * f) for m in (mg1, mg2))
    kw = {k: v for k, v in (("cold_friction_multiplier", friction), ("heat_capacity_j_per_k", heat_capacity),
                            ("block_heat_fraction", block_fraction)) if v is not None}
    if kw:
        th = dataclasses.replace(th, **kw)
    return dataclasses.replace(veh, battery=bat, engine=eng, mg1=mg1, mg2=mg2, engine_thermal=th)


class ColdStartHold:
    """A warm-up rule over a controller: the engine generates ``u_gen`` of MG1's rated power for the first
    ``hold_s`` of the drive (the catalyst's light-off and the engine's warm-up), then ``base`` decides.
    ``base`` sees every step, so its own state runs on."""

    def __init__(self, base, hold_s: float, u_gen: float) -> None:
        self.base, self.hold_s, self.u_gen = base, hold_s, u_gen

    def reset(self, n, cycle, vehicle):
        self.base.reset(n, cycle, vehicle)

    def __call__(self, obs):
        u1, u2 = self.base(obs)
        if obs.time_s < self.hold_s:
            u1 = np.maximum(u1, self.u_gen)
        return u1, u2


def _first_drive_held(ctrl, hold_s: float, u_gen: float):
    """A controller factory for :func:`simulate_ftp75` whose first drive (the cold start) starts with the
    warm-up rule; the hot start after the soak does not (the catalyst stays warm over a 10-minute stop)."""
    made = []

    def make():
        made.append(None)
        return ColdStartHold(ctrl(), hold_s, u_gen) if len(made) == 1 else ctrl()

    return make


def measure(veh, hold_s: float = 0.0, u_gen: float = 0.1) -> dict[str, float]:
    sim = Simulator(veh)
    out = {}
    for name, ctrl in CONTROLLERS.items():
        factory = _first_drive_held(ctrl, hold_s, u_gen) if hold_s > 0 else ctrl
        out[f"{name}_ftp75_city"] = simulate_ftp75(factory, SOC0, simulator=sim).summary["fuel_city_l_per_100km"]
        out[f"{name}_hwfet"] = simulate(ctrl(), "hwfet", SOC0, simulator=sim,
                                        record="summary").summary["fuel_total_corrected_l_per_100km"]
    return out


# One figure at a time at each end of its plausible range (docs/model.md, "Low-load figures"), then
# the combinations that raise the city fuel most.
VARIANTS = {
    "today's model": {},
    "aux 300 W": {"aux_w": 300.0},
    "aux 1050 W": {"aux_w": 1050.0},
    "start 0.3 g": {"start_g": 0.3},
    "start 1.0 g": {"start_g": 1.0},
    "machine losses x 2": {"machine_loss_factor": 2.0},
    "machine losses x 3": {"machine_loss_factor": 3.0},
    "engine fuel -4 % (40 % peak)": {"fuel_factor": 0.96},
    "warm-up fast (C 100 kJ/K, 0.7 to the block, friction 1.4)": {"heat_capacity": 100e3, "block_fraction": 0.7,
                                                                  "friction": 1.4},
    "warm-up slow (C 200 kJ/K, 0.3 to the block, friction 2.2)": {"heat_capacity": 200e3, "block_fraction": 0.3,
                                                                  "friction": 2.2},
    "aux 750 W": {"aux_w": 750.0},
    "aux 750 W + warm-up slow": {"aux_w": 750.0, "heat_capacity": 200e3, "block_fraction": 0.3, "friction": 2.2},
    "aux 750 W + machine losses x 2": {"aux_w": 750.0, "machine_loss_factor": 2.0},
    "warm-up rule: engine on 60 s at cold start, 10.5 kW": {"hold_s": 60.0},
    "warm-up rule: engine on 120 s at cold start, 10.5 kW": {"hold_s": 120.0},
    "losses x 2 + aux 1050 W": {"machine_loss_factor": 2.0, "aux_w": 1050.0},
    "losses x 3 + aux 1050 W + start 1.0 g": {"machine_loss_factor": 3.0, "aux_w": 1050.0, "start_g": 1.0},
}


def calibration() -> None:
    base = load_vehicle()
    pub_c, pub_h = PUBLISHED_L_PER_100KM["ftp75_city"], PUBLISHED_L_PER_100KM["hwfet"]
    print(f"published: FTP city {pub_c:.3f}, HWFET {pub_h:.3f} L/100 km (2022 Accord Hybrid, EPA Test Car List)")
    print("| variant | rule FTP-75 city | rule HWFET | aECMS FTP-75 city | aECMS HWFET |")
    print("|---|---|---|---|---|")
    for label, kw in VARIANTS.items():
        kw = dict(kw)
        hold = {k: kw.pop(k) for k in ("hold_s",) if k in kw}
        m = measure(variant(base, **kw), **hold)
        cells = []
        for name in CONTROLLERS:
            c, h = m[f"{name}_ftp75_city"], m[f"{name}_hwfet"]
            cells += [f"{c:.3f} ({(c / pub_c - 1) * 100:+.1f} %)", f"{h:.3f} ({(h / pub_h - 1) * 100:+.1f} %)"]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


def main(argv: list[str]) -> None:
    part = argv[0] if argv else "all"
    if part not in ("all", "figures", "calibration"):
        raise SystemExit(f"usage: run.py [all|figures|calibration], got {part!r}")
    if part in ("all", "figures"):
        low_load_figures()
    if part in ("all", "calibration"):
        calibration()


if __name__ == "__main__":
    main(sys.argv[1:])
