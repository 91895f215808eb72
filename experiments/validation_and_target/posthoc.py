"""Score every saved snapshot (hooked.py) of one seed on all 24 phase orders x 3 SoCs and the extra
non-test cycles, at the env's own target.

    python experiments/validation_and_target/posthoc.py RUNDIR    # -> RUNDIR/posthoc.json
"""
from __future__ import annotations

import itertools
import json
import sys

import numpy as np

ORD = ["learning_fixed" if p == (0, 1, 2, 3) else f"learning[{','.join(map(str, p))}]"
       for p in itertools.permutations(range(4))]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
S = np.array([0.25, 0.28, 0.30])


def main(argv: list[str]) -> None:
    import torch

    from phev_marl.sim.simulate import simulate
    from phev_marl.train.config import default_config
    from phev_marl.train.learners import build_learner
    from phev_marl.train.policy import controller_from_learner, summary_of

    torch.set_num_threads(1)
    d = argv[0].rstrip("/")
    snaps = torch.load(d + "/snaps.pt")
    learner = build_learner(default_config())
    out = []
    for sn in snaps[1:]:  # episode 0: the untrained policy, never charge-sustaining
        row = {"episode": sn["episode"], "frames": sn["frames"]}
        for stream in [k for k in sn if k == "online" or k.startswith("ema")]:
            ctrl = controller_from_learner(learner, actor_state=sn[stream])
            cases = {}
            for c in ORD + EXTRA:
                for soc0, s in zip(S.tolist(), simulate(ctrl, c, S, record="summary").summary):
                    s = summary_of(s)
                    cases[f"{c}@{soc0:g}"] = {
                        "soc_error_pct": s["soc_error_pct"], "soc_end": s["soc_end"],
                        "fuel_corrected_l_per_100km": s["fuel_corrected_l_per_100km"],
                        "fuel_total_corrected_l_per_100km": s.get("fuel_total_corrected_l_per_100km",
                                                                  s["fuel_corrected_l_per_100km"])}
            row[stream] = cases
        out.append(row)
        json.dump(out, open(d + "/posthoc.json", "w"))
        print(sn["episode"], flush=True)
    learner.env.close()


if __name__ == "__main__":
    main(sys.argv[1:])
