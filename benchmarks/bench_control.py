"""Benchmark (prints figures, asserts nothing): DP and ECMS wall times on WLTC, decision latency per controller.

    PYTHONPATH=. python benchmarks/bench_control.py [--convergence]

Targets on the 2-core development machine: DP on WLTC (1800 s) at SoC resolution 1e-4 in <= 10 s,
ECMS on WLTC in <= 1 s. Numba compilation is warmed up on a short cycle first and not counted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from phev_marl.control import (
    AdaptiveECMSController,
    DPConfig,
    ECMSController,
    RuleBasedController,
    convergence_check,
    from_actions,
    solve_dp,
)
from phev_marl.cycles import load
from phev_marl.sim import Simulator, simulate

from _timing import TimedController  # benchmarks/_timing.py (the script's folder is on sys.path)



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--convergence", action="store_true", help="also run the DP convergence check on WLTC")
    parser.add_argument("--soc", type=float, default=0.28)
    args = parser.parse_args()
    sim = Simulator()
    wltc = load("wltc")
    warm = load("udds").segment(0, 60)
    solve_dp(warm, args.soc, DPConfig(soc_step=1e-3, n_u1=5, n_u2=5), simulator=sim)
    simulate(ECMSController(2.7), warm, args.soc, simulator=sim)

    cfg = DPConfig(soc_step=1e-4, n_u1=41, n_u2=21)
    t0 = time.perf_counter()
    dp = solve_dp(wltc, args.soc, cfg, simulator=sim)
    t_dp = time.perf_counter() - t0
    d = dp.describe()
    print(f"DP   WLTC: {t_dp:6.2f} s  (target <= 10 s)  grid {d['grid_soc_step']:.1e} x {d['grid_points']} points, "
          f"{d['n_actions']} actions ({d['mean_kept_actions']:.1f} kept per step after pruning), "
          f"tables {d['time_tables_s']:.2f} s, backward {d['time_backward_s']:.2f} s, "
          f"forward {d['time_forward_s']:.3f} s, replay {d['time_replay_s']:.2f} s")
    print(f"           fuel {d['fuel_l_per_100km']:.3f} L/100 km, corrected {d['fuel_corrected_l_per_100km']:.3f}, "
          f"end SoC {d['soc_end_replayed']:.5f} (constraint >= {d['soc_end_min']:.5f}: {d['constraint_met']})")

    t0 = time.perf_counter()
    ec = simulate(ECMSController(2.64), wltc, args.soc, simulator=sim)
    t_ecms = time.perf_counter() - t0
    print(f"ECMS WLTC: {t_ecms:6.2f} s  (target <= 1 s)  21 x 11 candidates per step, s = 2.64 (timing only), "
          f"fuel {ec.summary['fuel_l_per_100km']:.3f} L/100 km, end SoC {ec.summary['soc_end']:.4f}")

    print("decision latency on WLTC (median / 99th percentile per step):")
    for name, ctrl in (("rule", RuleBasedController()), ("ecms", ECMSController(2.64)),
                       ("aecms", AdaptiveECMSController()), ("dp (replay)", from_actions(dp.u_mg1, dp.u_mg2))):
        timed = TimedController(ctrl)
        simulate(timed, wltc, args.soc, simulator=sim)
        t = np.array(timed.times) * 1e6
        print(f"  {name:>12s}: {np.median(t):8.1f} us / {np.percentile(t, 99):8.1f} us")

    if args.convergence:
        conv = convergence_check(wltc, args.soc, cfg)
        print(f"DP convergence on WLTC: grid 1e-4 -> 5e-5 changes fuel by {conv['change_grid_pct']:+.3f} %, "
              f"actions {cfg.n_u1}x{cfg.n_u2} -> {2 * cfg.n_u1 - 1}x{2 * cfg.n_u2 - 1} by {conv['change_actions_pct']:+.3f} % (threshold {conv['threshold_pct']} %): "
              f"converged={conv['converged']}")


if __name__ == "__main__":
    main()
