"""Every snapshot (hooked.py) x target shift: all 24 phase orders and the extra non-test cycles from
SoC 0.25 / 0.28 / 0.30 (12 vehicles a drive).

    python experiments/validation_and_target/dstudy.py STREAM SEED...   # -> $SNAPSHOT_DIR/hk/sSEED/dstudy_STREAM.json
"""
from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.selection import snapshot_dir  # noqa: E402

ORD = ["learning_fixed" if p == (0, 1, 2, 3) else f"learning[{','.join(map(str, p))}]"
       for p in itertools.permutations(range(4))]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
S = np.array([0.25, 0.28, 0.30])
D = np.array([0.0, 0.004, 0.008, 0.012])


def main(argv: list[str]) -> None:
    import torch

    from phev_marl.sim.simulate import simulate
    from phev_marl.train.config import default_config
    from phev_marl.train.learners import build_learner
    from phev_marl.train.policy import controller_from_learner, summary_of

    torch.set_num_threads(1)
    soc0 = np.repeat(S, len(D))
    shift = -np.tile(D, len(S))
    learner = build_learner(default_config())
    stream = argv[0]
    for seed in argv[1:]:
        d = f"{snapshot_dir()}/hk/s{seed}"
        snaps = torch.load(d + "/snaps.pt")[1:]
        out = []
        for sn in snaps:
            ctrl = controller_from_learner(learner, actor_state=sn[stream])
            ctrl.soc_ref_shift = shift
            cases = {}
            for c in ORD + EXTRA:
                for s0, sh, s in zip(soc0, shift, simulate(ctrl, c, soc0, record="summary").summary):
                    s = summary_of(s)
                    cases[f"{c}@{s0:g}|{-sh:g}"] = {
                        "soc_error_pct": s["soc_error_pct"], "soc_end": s["soc_end"],
                        "fuel_total_corrected_l_per_100km": s["fuel_total_corrected_l_per_100km"]}
            out.append({"episode": sn["episode"], "cases": cases})
            json.dump(out, open(f"{d}/dstudy_{stream}.json", "w"))
            print(seed, sn["episode"], flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
