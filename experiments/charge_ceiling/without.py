"""The kept policies on UDDS and WLTC from SoC 0.28 with and without the charge ceiling: the same-SoC
gap to DP and the SoC error (read after the decision, to report).

    python experiments/charge_ceiling/without.py RUN_DIR...
"""
from __future__ import annotations

import sys


def main(argv: list[str]) -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.control.dp import dp_fuel_to_end_soc
    from phev_marl.sim import simulate
    from phev_marl.sim.metrics import gap_to_optimum_pct
    from phev_marl.train.policy import load_controller, summary_of

    torch.set_num_threads(1)
    for run in argv:
        line = []
        for ceiling in ("on", "off"):
            ctrl = load_controller(run)
            if ceiling == "off":
                ctrl.charge_ceiling = None
            for c in ("udds", "wltc"):
                s = summary_of(simulate(ctrl, cycles.load(c), 0.28).summary)
                gap = gap_to_optimum_pct(s["fuel_total_l_per_100km"],
                                         dp_fuel_to_end_soc(cycles.load(c), 0.28, s["soc_end"]))
                line.append(f"{ceiling} {c} {gap:+.2f} % ({s['soc_error_pct']:.1f} %)")
        print(run, " | ".join(line), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
