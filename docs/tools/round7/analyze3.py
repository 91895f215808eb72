"""Round 7 (session 10): does adding a high-speed non-test cycle to the selection cases help?
Reads round 6's dstudy output (ROUND6_DIR/hk/sS/dstudy_online.json: every snapshot x shift on the 24
phase orders and NEDC, US06, HWFET, Artemis rural/urban from SoC 0.25/0.28/0.30) and compares
  WD   the default: snapshot and target shift chosen on the 12 validation orders x 3 SoCs;
  WDU  WD's cases + US06 x 3 SoCs;
  WDN  WD's cases + NEDC x 3 SoCs.
Each pair is judged on cases neither rule sees: the 12 audit orders x 3 SoCs plus the held-out
high-speed cycle (NEDC for WD vs WDU, US06 for WD vs WDN) x 3 SoCs. usage: python analyze3.py"""
import glob, itertools, json, os
import numpy as np
from scipy import stats
from phev_marl.train.trainer import selection_key
ROOT = os.environ.get("ROUND6_DIR", "/tmp/s9")
def name(p): return "learning_fixed" if p == (0, 1, 2, 3) else f"learning[{','.join(map(str, p))}]"
W = [(0,1,2,3),(3,2,1,0),(1,3,0,2),(2,0,1,3),(3,1,0,2),(3,0,1,2),(0,3,2,1),(0,2,3,1),(2,1,0,3),(1,0,3,2),(3,1,2,0),(0,3,1,2)]
AUD = [name(p) for p in itertools.permutations(range(4)) if p not in W]
W = [name(p) for p in W]
S = ["0.25", "0.28", "0.3"]; D = ["0", "0.004", "0.008", "0.012"]
def sub(cases, cycles, d):
    return {f"{c}@{s}": {**cases[f"{c}@{s}|{d}"], "fuel_corrected_l_per_100km": cases[f"{c}@{s}|{d}"]["fuel_total_corrected_l_per_100km"]}
            for c in cycles for s in S}
seeds = {}
for f in sorted(glob.glob(f"{ROOT}/hk/s*/dstudy_online.json")):
    rows = json.load(open(f)); seeds[int(f.split("/s")[-1].split("/")[0])] = rows
def pick(rows, cycles):
    best = None
    for i, r in enumerate(rows):
        for d in D:
            k = selection_key(sub(r["cases"], cycles, d))
            if best is None or k < best[0]: best = (k, i, d)
    return best
def ci(x):
    x = np.asarray(x); n = len(x); h = stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / np.sqrt(n)
    return f"{x.mean():+.4f} [{x.mean() - h:+.4f}, {x.mean() + h:+.4f}]"
rules = {"WD": W, "WDU": W + ["us06"], "WDN": W + ["nedc"]}
picks = {r: {s: pick(rows, cyc) for s, rows in seeds.items()} for r, cyc in rules.items()}
print("seeds", sorted(seeds))
for cand, held in (("WDU", "nedc"), ("WDN", "us06")):
    audit = AUD + [held]
    print(f"== {cand} against WD, audit: 12 orders x 3 SoCs + {held} x 3 SoCs")
    fuel = {}
    for r in ("WD", cand):
        out = []
        for s, rows in sorted(seeds.items()):
            k, i, d = picks[r][s]; a = sub(rows[i]["cases"], audit, d)
            err = max(x["soc_error_pct"] for x in a.values()); held_err = max(a[f"{held}@{x}"]["soc_error_pct"] for x in S)
            f = float(np.mean([a[f"{c}@{x}"]["fuel_total_corrected_l_per_100km"] for c in AUD for x in S]))
            out.append((s, rows[i]["episode"], d, k[0] == 0, err, held_err, f))
        fuel[r] = [o[-1] for o in out]
        print(f"{r:4s} own-CS {sum(o[3] for o in out)}/{len(out)} audit-CS {sum(o[4] <= 5 for o in out)}/{len(out)} "
              f"audit-orders fuel {np.mean(fuel[r]):.4f} | " + " ".join(f"s{o[0]}:ep{o[1]}/d{o[2]} a{o[4]:.1f} {held}{o[5]:.1f}" for o in out))
    print(f"     paired audit-orders fuel {cand} - WD: {ci(np.array(fuel[cand]) - np.array(fuel['WD']))}")
