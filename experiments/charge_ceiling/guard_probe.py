"""Inference-only probe: kept policies with a charge guard (MG1 idle, MG2 >= 0 while
SoC + braking_soc(speed) >= target + C, released below target + C - BAND). Non-test cases only: the 12
audit orders, NEDC, US06, HWFET and a 130 km/h cruise, x 3 SoCs.

It wraps the controller and reads the speed from the controller input; ``env.charge_ceiling`` reads
the cycle's sample speed, the same rule otherwise.

    for c in nan 0.012 0.015 0.02; do C=$c python experiments/charge_ceiling/guard_probe.py RUN...; done
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.cruise import cruise  # noqa: E402
from _lib.selection import AUD  # noqa: E402


def guarded(ctrl, vehicle, c: float, band: float):
    """``ctrl``'s decisions with the charge guard applied."""
    base = type(ctrl).__call__
    state = {}

    def call(obs):
        u1, u2 = base(ctrl, obs)
        if not np.isfinite(c):
            return u1, u2
        if obs.step == 0:
            state["blk"] = np.zeros(obs.soc.size, bool)
        seen = obs.soc + vehicle.braking_soc(obs.speed_mps)
        ceil = ctrl._soc_ref + c
        blk = state["blk"]
        blk[:] = np.where(blk, seen > ceil - band, seen >= ceil)
        u1[blk] = 0.0
        u2[blk] = np.maximum(u2[blk], 0.0)
        return u1, u2

    return call


def main(argv: list[str]) -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.sim.simulate import simulate
    from phev_marl.sim.vehicle import load_vehicle
    from phev_marl.train.policy import load_controller, summary_of

    torch.set_num_threads(1)
    c = float(os.environ.get("C", "nan"))
    band = float(os.environ.get("BAND", "0.003"))
    held = {"nedc": "nedc", "us06": "us06", "hwfet": "hwfet", "cruise130": cruise(130)[0]}
    soc0 = np.array([0.25, 0.28, 0.30])
    for run in argv:
        ctrl = load_controller(run)
        g = guarded(ctrl, load_vehicle(None), c, band)

        class Guarded:  # a callable with the controller's reset
            name = "guarded"

            def reset(self, n, cyc, veh):
                ctrl.reset(n, cyc, veh)

            def __call__(self, obs):
                return g(obs)

        driver = ctrl if not np.isfinite(c) else Guarded()

        def drive(cyc):
            return [summary_of(s) for s in simulate(driver, cycles.load(cyc), soc0, record="summary").summary]

        aud = [s for cyc in AUD for s in drive(cyc)]
        row = {"audit_err": max(s["soc_error_pct"] for s in aud),
               "audit_fuel": float(np.mean([s["fuel_total_corrected_l_per_100km"] for s in aud]))}
        for k, cyc in held.items():
            row[k] = max(s["soc_error_pct"] for s in drive(cyc))
        print(f"C={c} {run} " + " ".join(f"{k} {v:.4f}" if k == "audit_fuel" else f"{k} {v:.1f}"
                                         for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
