"""The model against the reference car's published test results: the validation table of docs/model.md.

    PYTHONPATH=. python docs/tools/validation_table.py            # the table (markdown), about a minute

Published: US EPA 2022 Test Car List, 2022 Honda Accord Hybrid, test vehicle DJC21C configuration 1
(3625 lb ETW, the road load of the reference car), Tier 2 certification gasoline; as bundled with
FASTSim (``resources/epa_vehdb/22-tstcar.csv``); L/100 km = 235.215 / mpg. The model: the reference car
(``load_vehicle()``), charge-sustaining from SoC 0.28, SoC-corrected, with the starts' fuel; the FTP-75
with a cold start at 25 deg C and the EPA's 43/57 city weighting (``phev_marl.sim.ftp``), HWFET and US06
from a warm engine; DP (no thermal state) on the warm UDDS, HWFET and US06, with the grid and actions
of ``phev-marl compare`` (``DPConfig()``). The bars and the test that holds the model to this table:
``tests/test_validation.py``.
"""

from __future__ import annotations

from phev_marl.control import AdaptiveECMSController, RuleBasedController
from phev_marl.control.dp import solve_dp
from phev_marl.sim import Simulator, simulate
from phev_marl.sim.ftp import simulate_ftp75

MPG_TO_L_PER_100KM = 235.215
SOC0 = 0.28
CONTROLLERS = {"rule": RuleBasedController, "aecms": AdaptiveECMSController}

# test -> (label, published mpg, the cycle DP and the warm drives use)
TESTS = {
    "ftp75_city": ("FTP-75, city weighting (70.9 mpg)", 70.9, "udds"),
    "hwfet": ("HWFET (HWFE, 70.5 mpg)", 70.5, "hwfet"),
    "us06": ("US06 (47.0 mpg)", 47.0, "us06"),
}
BAGS_MPG = (46.4, 113.1, 53.6)       # the car's FTP bags 1 / 2 / 3 (the same test)
COLD_CO_MPG = 48.6                   # the car's FTP at -7 deg C ("Cold CO")


def model_l_per_100km(test: str, method: str, sim: Simulator) -> float:
    """Rule-based or adaptive ECMS on one published test, L/100 km, as the table and its test measure it."""
    if test == "ftp75_city":
        return simulate_ftp75(CONTROLLERS[method], SOC0, simulator=sim).summary["fuel_city_l_per_100km"]
    return simulate(CONTROLLERS[method](), TESTS[test][2], SOC0, simulator=sim,
                    record="summary").summary["fuel_total_corrected_l_per_100km"]


def published_l_per_100km(test: str) -> float:
    return MPG_TO_L_PER_100KM / TESTS[test][1]


def main() -> None:
    sim = Simulator()
    density = sim.vehicle.engine.fuel_density_kg_per_l
    print("| test | the car (L/100 km) | rule-based | adaptive ECMS | DP (warm engine) "
          "| difference rule / aECMS / DP |")
    print("|---|---|---|---|---|---|")
    for test, (label, _, cycle) in TESTS.items():
        pub = published_l_per_100km(test)
        vals = [model_l_per_100km(test, m, sim) for m in CONTROLLERS]
        vals.append(solve_dp(cycle, SOC0, simulator=sim).summary["fuel_total_corrected_l_per_100km"])
        diffs = " / ".join(f"{(v / pub - 1) * 100:+.1f} %" for v in vals)
        print(f"| {label} | {pub:.3f} | " + " | ".join(f"{v:.3f}" for v in vals) + f" | {diffs} |", flush=True)

    def bags(res) -> str:   # g/km -> L/100 km
        return " / ".join(f"{b['fuel_total_corrected_g'] / b['distance_km'] / (density * 10):.2f}"
                          for b in res.bags.values())

    ftp = {m: simulate_ftp75(c, SOC0, simulator=sim) for m, c in CONTROLLERS.items()}
    pub_bags = " / ".join(f"{MPG_TO_L_PER_100KM / x:.2f}" for x in BAGS_MPG)
    print(f"| FTP bags 1 / 2 / 3 ({' / '.join(f'{x}' for x in BAGS_MPG)} mpg) | {pub_bags} | {bags(ftp['rule'])} "
          f"| {bags(ftp['aecms'])} | | bags are SoC-corrected in the model, not in the test |")
    cold = [simulate_ftp75(c, SOC0, simulator=sim, initial_engine_temp_c=-7.0).summary["fuel_city_l_per_100km"]
            for c in CONTROLLERS.values()]
    print(f"| FTP at -7 C (\"Cold CO\", {COLD_CO_MPG} mpg) | {MPG_TO_L_PER_100KM / COLD_CO_MPG:.2f} "
          f"| {cold[0]:.2f} | {cold[1]:.2f} | | not modelled beyond the engine's cold friction |")
    warm = [simulate_ftp75(c, SOC0, simulator=sim, initial_engine_temp_c=None).summary["fuel_city_l_per_100km"]
            for c in CONTROLLERS.values()]
    print(f"\nwithout the cold start (warm FTP-75) the city figures are {warm[0]:.3f} (rule-based) and "
          f"{warm[1]:.3f} (adaptive ECMS)")


if __name__ == "__main__":
    main()
