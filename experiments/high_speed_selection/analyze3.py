"""Does adding a high-speed non-test cycle to the selection cases help?

Reads validation_and_target/dstudy.py's output ($SNAPSHOT_DIR/hk/sS/dstudy_online.json: every snapshot
x shift on the 24 phase orders and NEDC, US06, HWFET, Artemis rural/urban from SoC 0.25/0.28/0.30)
and compares
  WD   the default: snapshot and target shift chosen on the 12 validation orders x 3 SoCs;
  WDU  WD's cases + US06 x 3 SoCs;
  WDN  WD's cases + NEDC x 3 SoCs.
Each pair is judged on cases neither rule sees: the 12 audit orders x 3 SoCs plus the held-out
high-speed cycle (NEDC for WD vs WDU, US06 for WD vs WDN) x 3 SoCs.

    SNAPSHOT_DIR=... python experiments/high_speed_selection/analyze3.py
"""
from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.selection import AUD, S, W, ci, pick, snapshot_dir, sub  # noqa: E402


def main() -> None:
    seeds = {}
    for f in sorted(glob.glob(f"{snapshot_dir()}/hk/s*/dstudy_online.json")):
        rows = json.load(open(f))
        seeds[int(f.split("/s")[-1].split("/")[0])] = rows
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
                k, i, d = picks[r][s]
                a = sub(rows[i]["cases"], audit, d)
                err = max(x["soc_error_pct"] for x in a.values())
                held_err = max(a[f"{held}@{x}"]["soc_error_pct"] for x in S)
                f = float(np.mean([a[f"{c}@{x}"]["fuel_total_corrected_l_per_100km"] for c in AUD for x in S]))
                out.append((s, rows[i]["episode"], d, k[0] == 0, err, held_err, f))
            fuel[r] = [o[-1] for o in out]
            print(f"{r:4s} own-CS {sum(o[3] for o in out)}/{len(out)} audit-CS {sum(o[4] <= 5 for o in out)}/{len(out)} "
                  f"audit-orders fuel {np.mean(fuel[r]):.4f} | "
                  + " ".join(f"s{o[0]}:ep{o[1]}/d{o[2]} a{o[4]:.1f} {held}{o[5]:.1f}" for o in out))
        print(f"     paired audit-orders fuel {cand} - WD: {ci(np.array(fuel[cand]) - np.array(fuel['WD']))}")


if __name__ == "__main__":
    main()
