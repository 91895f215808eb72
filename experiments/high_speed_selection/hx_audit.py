"""A run's kept policy on the 12 audit orders x 3 SoCs and, held out, US06, NEDC and a 125 km/h 600 s
cruise x 3 SoCs (no test cycle); with two labels, the paired audit fuel of the second minus the first.

    python experiments/high_speed_selection/hx_audit.py default=RUN,RUN,... HX=RUN,RUN,...
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.cruise import cruise  # noqa: E402
from _lib.selection import AUD, ci  # noqa: E402


def main(argv: list[str]) -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.sim.simulate import simulate
    from phev_marl.train.policy import load_controller, summary_of

    torch.set_num_threads(1)
    held = {"us06": "us06", "nedc": "nedc", "cruise125": cruise(125)[0]}
    soc0 = np.array([0.25, 0.28, 0.30])
    res = {}
    for arg in argv:
        label, runs = arg.split("=", 1)
        res[label] = []
        for run in runs.split(","):
            ctrl = load_controller(run)

            def drive(c):
                return [summary_of(s) for s in simulate(ctrl, cycles.load(c), soc0, record="summary").summary]

            aud = [s for c in AUD for s in drive(c)]
            row = {"audit_err": max(s["soc_error_pct"] for s in aud),
                   "audit_fuel": float(np.mean([s["fuel_total_corrected_l_per_100km"] for s in aud]))}
            for k, c in held.items():
                row[k] = max(s["soc_error_pct"] for s in drive(c))
            res[label].append(row)
            print(label, run, " ".join(f"{k} {v:.4f}" if k == "audit_fuel" else f"{k} {v:.1f}" for k, v in row.items()),
                  flush=True)
    labels = list(res)
    for lab in labels:
        r = res[lab]
        print(f"{lab}: audit-CS {sum(x['audit_err'] <= 5 for x in r)}/{len(r)}, audit+held-out CS "
              f"{sum(max(x['audit_err'], x['us06'], x['nedc'], x['cruise125']) <= 5 for x in r)}/{len(r)}, "
              f"audit fuel {np.mean([x['audit_fuel'] for x in r]):.4f}")
    if len(labels) == 2:
        d = [y["audit_fuel"] - x["audit_fuel"] for x, y in zip(res[labels[0]], res[labels[1]])]
        print(f"paired audit fuel {labels[1]} - {labels[0]}: {ci(d)}")


if __name__ == "__main__":
    main(sys.argv[1:])
