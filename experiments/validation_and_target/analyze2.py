"""Apply the rules V, D, SD, W, WD (snapshot and target shift, protocol.md) to dstudy.py's scores and
judge them on the 36 audit cases.

    SNAPSHOT_DIR=... python experiments/validation_and_target/analyze2.py [STREAM]   # -> $SNAPSHOT_DIR/analysis2_STREAM.json
"""
from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.selection import AUD, D, S, ci, name, snapshot_dir, sub  # noqa: E402

VALO = [name(p) for p in [(0, 1, 2, 3), (3, 2, 1, 0), (1, 3, 0, 2)]]
W = VALO + [name(p) for p in [(2, 0, 1, 3), (3, 1, 0, 2), (3, 0, 1, 2), (0, 3, 2, 1), (0, 2, 3, 1), (2, 1, 0, 3),
                              (1, 0, 3, 2), (3, 1, 2, 0), (0, 3, 1, 2)]]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]


def pick(rows, orders, deltas, fixed_ep=None):
    """(selection key, snapshot index, shift) of the best snapshot x shift on ``orders``."""
    from phev_marl.train.trainer import selection_key

    best = None
    for i, r in enumerate(rows):
        if fixed_ep is not None and r["episode"] != fixed_ep:
            continue
        for d in deltas:
            k = selection_key(sub(r["cases"], orders, d))
            if best is None or k < best[0]:
                best = (k, i, d)
    return best


def main(argv: list[str]) -> None:
    stream = argv[0] if argv else "online"
    root = snapshot_dir()
    seeds = {}
    for f in sorted(glob.glob(f"{root}/hk/s*/dstudy_{stream}.json")):
        rows = json.load(open(f))
        s = int(f.split("/s")[-1].split("/")[0])
        if len(rows) == 10:
            seeds[s] = rows
    res = {}
    for rule in ["V", "D", "SD", "W", "WD"]:
        out = []
        for s, rows in sorted(seeds.items()):
            if rule == "V":
                k, i, d = pick(rows, VALO, ["0"])
            elif rule == "D":
                k, i, d = pick(rows, VALO, D, fixed_ep=rows[pick(rows, VALO, ["0"])[1]]["episode"])
            elif rule == "SD":
                k, i, d = pick(rows, VALO, D)
            elif rule == "W":
                k, i, d = pick(rows, W, ["0"])
            else:
                k, i, d = pick(rows, W, D)
            c = rows[i]["cases"]
            a = sub(c, AUD, d)
            extra = max(c[f"{e}@{x}|{d}"]["soc_error_pct"] for e in EXTRA for x in S)
            out.append(dict(seed=s, ep=rows[i]["episode"], d=d, val_cs=k[0] == 0,
                            aud_err=max(x["soc_error_pct"] for x in a.values()),
                            aud_fuel=float(np.mean([x["fuel_total_corrected_l_per_100km"] for x in a.values()])),
                            extra=extra))
        res[rule] = out
    base = {o["seed"]: o for o in res["V"]}
    print("stream", stream, "seeds", sorted(seeds))
    for r, out in res.items():
        d = [o["aud_fuel"] - base[o["seed"]]["aud_fuel"] for o in out]
        print(f"{r:4s} valCS {sum(o['val_cs'] for o in out)}/{len(out)} audCS {sum(o['aud_err'] <= 5 for o in out)}/{len(out)} "
              f"extraCS {sum(o['extra'] <= 5 for o in out)}/{len(out)} audfuel {np.mean([o['aud_fuel'] for o in out]):.4f} "
              f"paired {ci(d) if len(d) > 1 else d} | "
              + " ".join(f"s{o['seed']}:ep{o['ep']}/d{o['d']} a{o['aud_err']:.1f} x{o['extra']:.1f}" for o in out))
    json.dump(res, open(f"{root}/analysis2_{stream}.json", "w"), indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
