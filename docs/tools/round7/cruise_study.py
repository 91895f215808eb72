"""Round 7 addendum: score every hooked.py snapshot x target shift on the 130 km/h cruise (cruise.py)
from SoC 0.25/0.28/0.30, then compare rule WDC (WD's 36 cases + the cruise x 3 SoCs) with WD on the
12 audit orders x 3 SoCs + US06 + NEDC x 3 SoCs. usage: ROUND6_DIR=... python cruise_study.py"""
import glob, json, os, sys
import numpy as np, torch
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import AUD, D, S, W, ci, pick, sub
from cruise import cruise
from phev_marl import cycles
from phev_marl.sim.simulate import simulate
from phev_marl.train.config import default_config
from phev_marl.train.learners import build_learner
from phev_marl.train.policy import controller_from_learner, summary_of
torch.set_num_threads(1)
ROOT = os.environ.get("ROUND6_DIR", "/tmp/s9")
soc0 = np.repeat([0.25, 0.28, 0.30], 4); shift = -np.tile([0.0, 0.004, 0.008, 0.012], 3)
path, _, _ = cruise(130)
cyc = cycles.load(path)
learner = build_learner(default_config(["trainer.num_threads=1"]))
seeds = {}
for f in sorted(glob.glob(f"{ROOT}/hk/s*/dstudy_online.json")):
    s = int(f.split("/s")[-1].split("/")[0]); rows = json.load(open(f))
    snaps = torch.load(os.path.dirname(f) + "/snaps.pt")[1:]
    for r, sn in zip(rows, snaps):
        assert r["episode"] == sn["episode"]
        ctrl = controller_from_learner(learner, actor_state=sn["online"]); ctrl.soc_ref_shift = shift
        for s0, sh, m in zip(soc0, shift, simulate(ctrl, cyc, soc0, record="summary").summary):
            m = summary_of(m)
            r["cases"][f"cruise130@{s0:g}|{-sh:g}"] = {k: m[k] for k in ("soc_error_pct", "soc_end", "fuel_total_corrected_l_per_100km")}
    seeds[s] = rows
fuel = {}
for rule, names in (("WD", W), ("WDC", W + ["cruise130"])):
    out = []
    for s, rows in sorted(seeds.items()):
        k, i, d = pick(rows, names); c = rows[i]["cases"]
        a = sub(c, AUD, d); worst = lambda n: max(c[f"{n}@{x}|{d}"]["soc_error_pct"] for x in S)
        out.append((s, rows[i]["episode"], d, k[0] == 0, max(v["soc_error_pct"] for v in a.values()), worst("us06"), worst("nedc"),
                    worst("cruise130"), float(np.mean([v["fuel_total_corrected_l_per_100km"] for v in a.values()]))))
    fuel[rule] = [o[-1] for o in out]
    print(f"{rule:4s} own-CS {sum(o[3] for o in out)}/5 CS on audit orders+US06 {sum(max(o[4], o[5]) <= 5 for o in out)}/5, "
          f"+NEDC too {sum(max(o[4], o[5], o[6]) <= 5 for o in out)}/5, audit fuel {np.mean(fuel[rule]):.4f} | "
          + " ".join(f"s{o[0]}:ep{o[1]}/d{o[2]} aud{o[4]:.1f} us06 {o[5]:.1f} nedc {o[6]:.1f} cruise {o[7]:.1f}" for o in out))
print("paired audit fuel WDC - WD:", ci(np.array(fuel["WDC"]) - np.array(fuel["WD"])))
json.dump({s: rows for s, rows in seeds.items()}, open(f"{ROOT}/cruise_study.json", "w"))
