"""Tank-to-wheel efficiency of the rule-based controller, charge-sustaining, with the loss breakdown.

    PYTHONPATH=. python docs/tools/ttw_efficiency.py [--cycle hwfet] [--soc 0.28] [--controller rule]

Prints, for one drive of the cycle:

* the positive wheel energy (what the road load and the accelerations take), the fuel energy (raw and
  corrected to zero SoC change, docs/metrics.md) and the tank-to-wheel efficiency
  ``TTW = E_wheel+ / (corrected fuel x LHV)``;
* where the fuel energy went: engine, MG1, MG2 (the MG2 loss at zero torque, i.e. its spin loss, is
  printed beside it), battery, friction brakes, auxiliary load, and what regeneration took back;
* the engine's mean efficiency while on and its share of the map's peak;
* the range this class of hybrid reaches (docs/model.md, "Plausibility"), and whether the figure is
  inside it.

Charge-sustaining: the rule-based controller holds SoC near 0.27-0.30; the residual SoC change is
charged at the vehicle's charge-equivalent efficiency (the corrected fuel), so the TTW figure is the
charge-sustaining one. The script uses only the simulator's public outputs, so the same command
measures any commit of the model (docs/model.md's "what changed" table was made that way).
"""

from __future__ import annotations

import argparse

import numpy as np

from phev_marl.control import AdaptiveECMSController, RuleBasedController
from phev_marl.cycles import load
from phev_marl.sim import Simulator, load_vehicle, simulate
from phev_marl.sim import kernel as K

# The range docs/model.md justifies for the tank-to-wheel efficiency of a full (power-split or
# series-parallel) hybrid on the highway cycle, charge-sustaining: see "Plausibility" there.
TTW_RANGE_HWFET = (0.32, 0.40)


def _zero_torque_loss_w(sim: Simulator, speed_rad_per_s: np.ndarray, machine: str) -> np.ndarray:
    """A machine's loss at zero torque (its spin loss) at the given speeds: the spin-loss model where the
    vehicle has one, else the loss map read at zero torque (the first vehicle model)."""
    m = getattr(sim.vehicle, machine)
    if hasattr(m, "spin_loss_w"):
        return np.asarray(m.spin_loss_w(speed_rad_per_s), dtype=np.float64)
    out = np.empty(speed_rad_per_s.size)
    K.interp2_many(m.loss_map.x, m.loss_map.y, m.loss_map.z, np.abs(speed_rad_per_s),
                   np.zeros(speed_rad_per_s.size), out)
    return np.where(speed_rad_per_s == 0.0, 0.0, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycle", default="hwfet")
    parser.add_argument("--soc", type=float, default=0.28)
    parser.add_argument("--controller", default="rule", choices=("rule", "aecms"))
    parser.add_argument("--vehicle", default=None, help="a shipped vehicle name or a .toml path")
    args = parser.parse_args()

    veh = load_vehicle(args.vehicle)
    sim = Simulator(veh)
    cyc = load(args.cycle)
    ctrl = RuleBasedController() if args.controller == "rule" else AdaptiveECMSController()
    res = simulate(ctrl, cyc, args.soc, simulator=sim)
    tr, s = res.trace, res.summary
    dt = veh.dt_s
    lhv = veh.engine.fuel_lhv_j_per_g

    def kwh(x: np.ndarray) -> float:
        return float(np.sum(x) * dt / 3.6e6)

    e_wheel_pos = kwh(np.maximum(tr["p_wheel_w"], 0.0))
    e_wheel_neg = kwh(np.minimum(tr["p_wheel_w"], 0.0))
    # With the engine starts' fuel where the model has it (older commits have no start cost).
    e_fuel = s.get("fuel_total_g", s["fuel_g"]) * lhv / 3.6e6
    e_fuel_corr = s.get("fuel_total_corrected_g", s["fuel_corrected_g"]) * lhv / 3.6e6
    ttw = e_wheel_pos / e_fuel_corr if e_fuel_corr > 0 else float("nan")
    spin2 = _zero_torque_loss_w(sim, tr["mg2_speed_rad_per_s"], "mg2")
    spin1 = _zero_torque_loss_w(sim, tr["mg1_speed_rad_per_s"], "mg1")
    on = tr["mode"] >= 1
    p_eng_on = tr["p_eng_w"][on]
    eta_eng = float(np.sum(p_eng_on) / np.sum(tr["p_fuel_w"][on])) if on.any() else float("nan")
    with np.errstate(divide="ignore", invalid="ignore"):
        eta_steps = np.where(tr["p_fuel_w"] > 0, tr["p_eng_w"] / tr["p_fuel_w"], 0.0)

    print(f"{ctrl.name} on {cyc.name} ({cyc.distance_km:.2f} km) from SoC {args.soc:.3f}, vehicle {veh.name}")
    print(f"  end SoC {s['soc_end']:.4f}; fuel {s['fuel_l_per_100km']:.3f} L/100 km raw, "
          f"{s['fuel_corrected_l_per_100km']:.3f} corrected; engine starts {s['engine_starts']}")
    print(f"  positive wheel energy {e_wheel_pos:.3f} kWh (negative {e_wheel_neg:.3f} kWh)")
    print(f"  fuel energy {e_fuel:.3f} kWh raw, {e_fuel_corr:.3f} kWh corrected (engine starts included)")
    print(f"  TANK-TO-WHEEL EFFICIENCY (positive wheel / corrected fuel): {100 * ttw:.1f} %  "
          f"(range for this class on HWFET, docs/model.md: {100 * TTW_RANGE_HWFET[0]:.0f}-"
          f"{100 * TTW_RANGE_HWFET[1]:.0f} %)")
    print("  losses, kWh (share of the corrected fuel energy):")
    rows = [("engine", kwh(tr["loss_eng_w"])),
            ("MG1", kwh(tr["loss_mg1_w"])),
            ("MG2", kwh(tr["loss_mg2_w"])),
            ("  of which MG2 at zero torque (spin)", kwh(spin2)),
            ("  MG1 at zero torque where it spins", kwh(spin1)),
            ("battery (R I^2)", kwh(tr["loss_batt_w"])),
            ("friction brakes", kwh(tr["p_brake_w"])),
            ("auxiliary load", kwh(tr["p_aux_w"]))]
    if "engine_start_fuel_g" in s:
        rows.append(("engine starts (fuel)", s["engine_start_fuel_g"] * lhv / 3.6e6))
    for name, val in rows:
        print(f"    {name:<40s} {val:8.3f}  ({100 * val / e_fuel_corr:5.1f} %)")
    print(f"  engine: mean efficiency while on {100 * eta_eng:.1f} % (max step {100 * eta_steps.max():.1f} %), "
          f"on {np.count_nonzero(on)} of {on.size} steps")
    print(f"  MG2 loss / positive wheel energy: {100 * kwh(tr['loss_mg2_w']) / e_wheel_pos:.1f} %; "
          f"max MG2 speed {tr['mg2_speed_rad_per_s'].max() * 60 / (2 * np.pi):.0f} rpm")
    inside = TTW_RANGE_HWFET[0] <= ttw <= TTW_RANGE_HWFET[1]
    print(f"  inside the documented range: {inside}")


if __name__ == "__main__":
    main()
