"""Score every hooked.py snapshot x target shift on the 130 km/h cruise (experiments/_lib/cruise.py)
from SoC 0.25/0.28/0.30, then compare rule WDC (WD's 36 cases + the cruise x 3 SoCs) with WD on the
12 audit orders x 3 SoCs + US06 + NEDC x 3 SoCs.

    SNAPSHOT_DIR=... python experiments/high_speed_selection/cruise_study.py   # -> $SNAPSHOT_DIR/cruise_study.json
"""
from __future__ import annotations

import glob
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.cruise import cruise  # noqa: E402
from _lib.selection import AUD, S, W, ci, pick, snapshot_dir, sub  # noqa: E402


def main() -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.sim.simulate import simulate
    from phev_marl.train.config import default_config
    from phev_marl.train.learners import build_learner
    from phev_marl.train.policy import controller_from_learner, summary_of

    torch.set_num_threads(1)
    root = snapshot_dir()
    soc0 = np.repeat([0.25, 0.28, 0.30], 4)
    shift = -np.tile([0.0, 0.004, 0.008, 0.012], 3)
    path, _, _ = cruise(130)
    cyc = cycles.load(path)
    learner = build_learner(default_config(["trainer.num_threads=1"]))
    seeds = {}
    for f in sorted(glob.glob(f"{root}/hk/s*/dstudy_online.json")):
        s = int(f.split("/s")[-1].split("/")[0])
        rows = json.load(open(f))
        snaps = torch.load(os.path.dirname(f) + "/snaps.pt")[1:]
        for r, sn in zip(rows, snaps):
            assert r["episode"] == sn["episode"]
            ctrl = controller_from_learner(learner, actor_state=sn["online"])
            ctrl.soc_ref_shift = shift
            for s0, sh, m in zip(soc0, shift, simulate(ctrl, cyc, soc0, record="summary").summary):
                m = summary_of(m)
                r["cases"][f"cruise130@{s0:g}|{-sh:g}"] = {
                    k: m[k] for k in ("soc_error_pct", "soc_end", "fuel_total_corrected_l_per_100km")}
        seeds[s] = rows
    fuel = {}
    for rule, names in (("WD", W), ("WDC", W + ["cruise130"])):
        out = []
        for s, rows in sorted(seeds.items()):
            k, i, d = pick(rows, names)
            c = rows[i]["cases"]
            a = sub(c, AUD, d)

            def worst(n):
                return max(c[f"{n}@{x}|{d}"]["soc_error_pct"] for x in S)

            out.append((s, rows[i]["episode"], d, k[0] == 0, max(v["soc_error_pct"] for v in a.values()),
                        worst("us06"), worst("nedc"), worst("cruise130"),
                        float(np.mean([v["fuel_total_corrected_l_per_100km"] for v in a.values()]))))
        fuel[rule] = [o[-1] for o in out]
        print(f"{rule:4s} own-CS {sum(o[3] for o in out)}/5 CS on audit orders+US06 {sum(max(o[4], o[5]) <= 5 for o in out)}/5, "
              f"+NEDC too {sum(max(o[4], o[5], o[6]) <= 5 for o in out)}/5, audit fuel {np.mean(fuel[rule]):.4f} | "
              + " ".join(f"s{o[0]}:ep{o[1]}/d{o[2]} aud{o[4]:.1f} us06 {o[5]:.1f} nedc {o[6]:.1f} cruise {o[7]:.1f}"
                         for o in out))
    print("paired audit fuel WDC - WD:", ci(np.array(fuel["WDC"]) - np.array(fuel["WD"])))
    json.dump({s: rows for s, rows in seeds.items()}, open(f"{root}/cruise_study.json", "w"))


if __name__ == "__main__":
    main()
