"""Addendum 2: a run's kept policy on the 12 audit orders x 3 SoCs and, held out, US06, NEDC and a
125 km/h 600 s cruise x 3 SoCs (no test cycle). usage: python hx_audit.py LABEL=RUN,RUN,... ..."""
import os, sys
import numpy as np, torch
from scipy import stats
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import AUD
from cruise import cruise
from phev_marl import cycles
from phev_marl.sim.simulate import simulate
from phev_marl.train.policy import load_controller, summary_of
torch.set_num_threads(1)
HELD = {"us06": "us06", "nedc": "nedc", "cruise125": cruise(125)[0]}
soc0 = np.array([0.25, 0.28, 0.30])
res = {}
for arg in sys.argv[1:]:
    label, runs = arg.split("=", 1)
    res[label] = []
    for run in runs.split(","):
        ctrl = load_controller(run)
        drive = lambda c: [summary_of(s) for s in simulate(ctrl, cycles.load(c), soc0, record="summary").summary]
        aud = [s for c in AUD for s in drive(c)]
        row = {"audit_err": max(s["soc_error_pct"] for s in aud),
               "audit_fuel": float(np.mean([s["fuel_total_corrected_l_per_100km"] for s in aud]))}
        for k, c in HELD.items():
            row[k] = max(s["soc_error_pct"] for s in drive(c))
        res[label].append(row)
        print(label, run, " ".join(f"{k} {v:.4f}" if k == "audit_fuel" else f"{k} {v:.1f}" for k, v in row.items()), flush=True)
labels = list(res)
for lab in labels:
    r = res[lab]
    print(f"{lab}: audit-CS {sum(x['audit_err'] <= 5 for x in r)}/{len(r)}, audit+held-out CS "
          f"{sum(max(x['audit_err'], x['us06'], x['nedc'], x['cruise125']) <= 5 for x in r)}/{len(r)}, audit fuel {np.mean([x['audit_fuel'] for x in r]):.4f}")
if len(labels) == 2:
    d = np.array([y["audit_fuel"] - x["audit_fuel"] for x, y in zip(res[labels[0]], res[labels[1]])])
    h = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    print(f"paired audit fuel {labels[1]} - {labels[0]}: {d.mean():+.4f} [{d.mean() - h:+.4f}, {d.mean() + h:+.4f}]")
