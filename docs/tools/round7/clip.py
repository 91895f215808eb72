"""Inference-only check (not a test cycle read): the kept policies with the observed speed clipped to
the learning cycle's top speed. usage: clip.py RUN... ; prints worst SoC error per non-test cycle."""
import sys, numpy as np, torch
from phev_marl.envs import observation as O
from phev_marl import cycles
from phev_marl.train.policy import load_controller, summary_of
from phev_marl.sim.simulate import simulate
torch.set_num_threads(1)
lc = cycles.load("learning_fixed"); VMAX = float(np.max(lc.speed_mps))
orig = O.ObservationLayout.cycle_features
def clipped(self, out, t, v, a, k, n):
    orig(self, out, t, np.minimum(v, VMAX), a, k, n)
CYC = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]
soc0 = np.array([0.25, 0.28, 0.30])
for run in sys.argv[1:]:
    row = []
    for mode in ("plain", "clip"):
        O.ObservationLayout.cycle_features = clipped if mode == "clip" else orig
        ctrl = load_controller(run)
        errs, fuels = [], []
        for c in CYC:
            ss = [summary_of(s) for s in simulate(ctrl, c, soc0, record="summary").summary]
            errs.append(max(s["soc_error_pct"] for s in ss)); fuels.append(np.mean([s["fuel_total_corrected_l_per_100km"] for s in ss]))
        row.append(f"{mode}: " + " ".join(f"{c}:{e:.1f}%/{f:.3f}" for c, e, f in zip(CYC, errs, fuels)))
    print(run, "vmax km/h", round(VMAX * 3.6, 1)); print("  " + "\n  ".join(row), flush=True)
