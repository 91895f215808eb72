"""Every snapshot (hooked.py) x target shift delta: all 24 phase orders and the extra cycles from
SoC 0.25/0.28/0.30 (12 vehicles a drive). usage: dstudy.py STREAM SEED... -> hk/sS/dstudy_STREAM.json"""
import sys, json, itertools, os, numpy as np, torch
from phev_marl.train.config import default_config
from phev_marl.train.learners import build_learner
from phev_marl.train.policy import controller_from_learner, summary_of
from phev_marl.sim.simulate import simulate
ROOT = os.environ.get("ROUND6_DIR", "/tmp/s9")  # where hooked.py wrote the runs (ROOT/hk/sS)
torch.set_num_threads(1)
ORD = ["learning_fixed" if p == (0,1,2,3) else f"learning[{','.join(map(str,p))}]" for p in itertools.permutations(range(4))]
EXTRA = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
S = np.array([0.25, 0.28, 0.30]); D = np.array([0.0, 0.004, 0.008, 0.012])
soc0 = np.repeat(S, len(D)); shift = -np.tile(D, len(S))
learner = build_learner(default_config())
stream = sys.argv[1]
for seed in sys.argv[2:]:
    d = f"{ROOT}/hk/s{seed}"
    snaps = torch.load(d + "/snaps.pt")[1:]
    out = []
    for sn in snaps:
        ctrl = controller_from_learner(learner, actor_state=sn[stream])
        ctrl.soc_ref_shift = shift
        cases = {}
        for c in ORD + EXTRA:
            for s0, sh, s in zip(soc0, shift, simulate(ctrl, c, soc0, record="summary").summary):
                s = summary_of(s)
                cases[f"{c}@{s0:g}|{-sh:g}"] = {"soc_error_pct": s["soc_error_pct"], "soc_end": s["soc_end"],
                    "fuel_total_corrected_l_per_100km": s["fuel_total_corrected_l_per_100km"]}
        out.append({"episode": sn["episode"], "cases": cases})
        json.dump(out, open(f"{d}/dstudy_{stream}.json", "w"))
        print(seed, sn["episode"], flush=True)
