import json, glob, itertools, numpy as np, sys
from scipy import stats
from phev_marl.train.trainer import selection_key
import os
ROOT = os.environ.get("ROUND6_DIR", "/tmp/s9")  # where hooked.py wrote the runs (ROOT/hk/sS)
def name(p): return "learning_fixed" if p == (0,1,2,3) else f"learning[{','.join(map(str,p))}]"
VALO = [(0,1,2,3),(3,2,1,0),(1,3,0,2)]
W = VALO + [(2,0,1,3),(3,1,0,2),(3,0,1,2),(0,3,2,1),(0,2,3,1),(2,1,0,3),(1,0,3,2),(3,1,2,0),(0,3,1,2)]
AUD = [p for p in itertools.permutations(range(4)) if p not in W]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
S = ["0.25", "0.28", "0.3"]; D = ["0", "0.004", "0.008", "0.012"]
stream = sys.argv[1] if len(sys.argv) > 1 else "online"
def sub(cases, orders, d):
    out = {}
    for p in orders:
        for s in S:
            c = cases[f"{name(p)}@{s}|{d}"]; out[f"{name(p)}@{s}"] = {**c, "fuel_corrected_l_per_100km": c["fuel_total_corrected_l_per_100km"]}
    return out
def ex(cases, d): return max(cases[f"{e}@{s}|{d}"]["soc_error_pct"] for e in EXTRA for s in S)
seeds = {}
for f in sorted(glob.glob(f"{ROOT}/hk/s*/dstudy_{stream}.json")):
    rows = json.load(open(f)); s = int(f.split("/s")[-1].split("/")[0])
    if len(rows) == 10: seeds[s] = rows
def pick(rows, orders, deltas, fixed_ep=None):
    best = None
    for i, r in enumerate(rows):
        if fixed_ep is not None and r["episode"] != fixed_ep: continue
        for d in deltas:
            k = selection_key(sub(r["cases"], orders, d))
            if best is None or k < best[0]: best = (k, i, d)
    return best
res = {}
for rule in ["V", "D", "SD", "W", "WD"]:
    out = []
    for s, rows in sorted(seeds.items()):
        if rule == "V": k, i, d = pick(rows, VALO, ["0"])
        elif rule == "D": k, i, d = pick(rows, VALO, D, fixed_ep=rows[pick(rows, VALO, ["0"])[1]]["episode"])
        elif rule == "SD": k, i, d = pick(rows, VALO, D)
        elif rule == "W": k, i, d = pick(rows, W, ["0"])
        else: k, i, d = pick(rows, W, D)
        c = rows[i]["cases"]; a = sub(c, AUD, d)
        out.append(dict(seed=s, ep=rows[i]["episode"], d=d, val_cs=k[0] == 0, aud_err=max(x["soc_error_pct"] for x in a.values()),
                        aud_fuel=float(np.mean([x["fuel_total_corrected_l_per_100km"] for x in a.values()])), extra=ex(c, d)))
    res[rule] = out
def ci(x):
    x = np.asarray(x); n = len(x); h = stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / np.sqrt(n) if n > 1 else 0
    return f"{x.mean():+.4f} [{x.mean()-h:+.4f}, {x.mean()+h:+.4f}]"
base = {o["seed"]: o for o in res["V"]}
print("stream", stream, "seeds", sorted(seeds))
for r, out in res.items():
    d = [o["aud_fuel"] - base[o["seed"]]["aud_fuel"] for o in out]
    print(f"{r:4s} valCS {sum(o['val_cs'] for o in out)}/{len(out)} audCS {sum(o['aud_err'] <= 5 for o in out)}/{len(out)} extraCS {sum(o['extra'] <= 5 for o in out)}/{len(out)} audfuel {np.mean([o['aud_fuel'] for o in out]):.4f} paired {ci(d)} | " +
          " ".join(f"s{o['seed']}:ep{o['ep']}/d{o['d']} a{o['aud_err']:.1f} x{o['extra']:.1f}" for o in out))
json.dump(res, open(f"{ROOT}/analysis2_{stream}.json", "w"), indent=1)
