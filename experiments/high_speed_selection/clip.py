"""Inference-only check (no test cycle read): the kept policies with the observed speed clipped to the
learning cycle's top speed; prints the worst SoC error and mean fuel per non-test cycle.

    python experiments/high_speed_selection/clip.py RUN_DIR...
"""
from __future__ import annotations

import sys

import numpy as np

CYC = ["nedc", "us06", "hwfet", "artemis_rural", "artemis_urban"]


def main(argv: list[str]) -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.envs import observation as O
    from phev_marl.sim.simulate import simulate
    from phev_marl.train.policy import load_controller, summary_of

    torch.set_num_threads(1)
    vmax = float(np.max(cycles.load("learning_fixed").speed_mps))
    orig = O.ObservationLayout.cycle_features

    def clipped(self, out, t, v, a, k, n):
        orig(self, out, t, np.minimum(v, vmax), a, k, n)

    soc0 = np.array([0.25, 0.28, 0.30])
    try:
        for run in argv:
            row = []
            for mode in ("plain", "clip"):
                O.ObservationLayout.cycle_features = clipped if mode == "clip" else orig
                ctrl = load_controller(run)
                errs, fuels = [], []
                for c in CYC:
                    ss = [summary_of(s) for s in simulate(ctrl, c, soc0, record="summary").summary]
                    errs.append(max(s["soc_error_pct"] for s in ss))
                    fuels.append(np.mean([s["fuel_total_corrected_l_per_100km"] for s in ss]))
                row.append(f"{mode}: " + " ".join(f"{c}:{e:.1f}%/{f:.3f}" for c, e, f in zip(CYC, errs, fuels)))
            print(run, "vmax km/h", round(vmax * 3.6, 1))
            print("  " + "\n  ".join(row), flush=True)
    finally:
        O.ObservationLayout.cycle_features = orig


if __name__ == "__main__":
    main(sys.argv[1:])
