"""Apply the declared selection rules V, E_t, W, WE_t, W3, WE3_t to the post-hoc snapshot scores
(posthoc.py) and judge them on the 36 audit cases (protocol.md).

    SNAPSHOT_DIR=... python experiments/validation_and_target/analyze.py   # -> $SNAPSHOT_DIR/analysis.json
"""
from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.selection import AUD, ci, name, snapshot_dir  # noqa: E402

VALO = [(0, 1, 2, 3), (3, 2, 1, 0), (1, 3, 0, 2)]
W = VALO + [(2, 0, 1, 3), (3, 1, 0, 2), (3, 0, 1, 2), (0, 3, 2, 1), (0, 2, 3, 1), (2, 1, 0, 3), (1, 0, 3, 2),
            (3, 1, 2, 0), (0, 3, 1, 2)]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
S = ["0.25", "0.28", "0.3"]
RULES = {"V": ("online", VALO, 5), **{f"E{t}": (f"ema{t}", VALO, 5) for t in ("0.001", "0.003", "0.01")},
         "W": ("online", W, 5), **{f"WE{t}": (f"ema{t}", W, 5) for t in ("0.001", "0.003", "0.01")},
         "W3": ("online", W, 3), **{f"WE3_{t}": (f"ema{t}", W, 3) for t in ("0.001", "0.003", "0.01")}}


def sub(cases, names):
    return {f"{n}@{s}": cases[f"{n}@{s}"] for n in names for s in S}


def main() -> None:
    from phev_marl.train.trainer import selection_key

    root = snapshot_dir()
    seeds = {}
    for f in sorted(glob.glob(f"{root}/hk/s*/posthoc.json")):
        rows = json.load(open(f))
        s = int(f.split("/s")[-1].split("/")[0])
        if len(rows) == 10:
            seeds[s] = rows
    res = {}
    for r, (stream, orders, lim) in RULES.items():
        out = []
        names = [name(p) for p in orders]
        for s, rows in sorted(seeds.items()):
            keys = [selection_key(sub(row[stream], names), lim) for row in rows]
            i = min(range(len(rows)), key=lambda j: keys[j])  # first of equals, as the trainer's strict <
            c = rows[i][stream]
            a = sub(c, AUD)
            v9 = sub(c, [name(p) for p in VALO])
            out.append(dict(seed=s, ep=rows[i]["episode"], val_cs=keys[i][0] == 0,
                            val9_err=max(x["soc_error_pct"] for x in v9.values()),
                            aud_err=max(x["soc_error_pct"] for x in a.values()),
                            aud_fuel=float(np.mean([x["fuel_total_corrected_l_per_100km"] for x in a.values()])),
                            extra=max(c[f"{e}@{q}"]["soc_error_pct"] for e in EXTRA for q in S),
                            nedc=max(c[f"nedc@{q}"]["soc_error_pct"] for q in S)))
        res[r] = out
    base = {o["seed"]: o for o in res["V"]}
    print("seeds", sorted(seeds))
    for r, out in res.items():
        n_aud = sum(o["aud_err"] <= 5 for o in out)
        n_val = sum(o["val_cs"] for o in out)
        d = [o["aud_fuel"] - base[o["seed"]]["aud_fuel"] for o in out]
        print(f"{r:10s} valCS {n_val}/{len(out)} audCS {n_aud}/{len(out)} "
              f"audfuel {np.mean([o['aud_fuel'] for o in out]):.4f} paired {ci(d) if len(d) > 1 else d} | "
              + " ".join(f"s{o['seed']}:ep{o['ep']} a{o['aud_err']:.1f} x{o['extra']:.1f}" for o in out))
    json.dump(res, open(f"{root}/analysis.json", "w"), indent=1)


if __name__ == "__main__":
    main()
