"""Inference-only probe: kept policies with a charge guard (MG1 idle, MG2 >= 0 while SoC + braking(v) >= ref + c,
released below ref + c - band). Non-test cases only: 12 audit orders, NEDC, US06, HWFET, 130 km/h cruise, x 3 SoCs.
As run in session 11, before env.charge_ceiling existed: it wraps the controller and reads the speed from the
controller input; env.charge_ceiling reads the cycle's sample speed, the same rule otherwise."""
import os, sys
import numpy as np, torch
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "round7"))
from common import AUD
from cruise import cruise
from phev_marl import cycles
from phev_marl.sim.simulate import simulate
from phev_marl.train.policy import load_controller, summary_of
torch.set_num_threads(1)
C = float(os.environ.get("C", "nan")); BAND = float(os.environ.get("BAND", "0.003"))
HELD = {"nedc": "nedc", "us06": "us06", "hwfet": "hwfet", "cruise130": cruise(130)[0]}
soc0 = np.array([0.25, 0.28, 0.30])

def guarded(ctrl):
    base = type(ctrl).__call__
    state = {}
    def call(obs):
        u1, u2 = base(ctrl, obs)
        if not np.isfinite(C):
            return u1, u2
        if obs.step == 0:
            state["blk"] = np.zeros(obs.soc.size, bool)
        seen = obs.soc + ctrl._vehicle_ref.braking_soc(obs.speed_mps)
        ceil = ctrl._soc_ref + C
        blk = state["blk"]
        blk[:] = np.where(blk, seen > ceil - BAND, seen >= ceil)
        u1[blk] = 0.0
        u2[blk] = np.maximum(u2[blk], 0.0)
        return u1, u2
    return call

for run in sys.argv[1:]:
    ctrl = load_controller(run)
    from phev_marl.sim.vehicle import load_vehicle
    ctrl._vehicle_ref = load_vehicle(None)
    g = guarded(ctrl)
    class W:  # a callable with the controller's reset
        def reset(self, n, cyc, veh): ctrl.reset(n, cyc, veh)
        def __call__(self, obs): return g(obs)
    w = W()
    for attr in ("name",): setattr(w, attr, "guarded")
    def drive(c):
        return [summary_of(s) for s in simulate(ctrl if not np.isfinite(C) else w, cycles.load(c), soc0, record="summary").summary]
    aud = [s for c in AUD for s in drive(c)]
    row = {"audit_err": max(s["soc_error_pct"] for s in aud),
           "audit_fuel": float(np.mean([s["fuel_total_corrected_l_per_100km"] for s in aud]))}
    for k, c in HELD.items():
        row[k] = max(s["soc_error_pct"] for s in drive(c))
    print(f"C={C} {run} " + " ".join(f"{k} {v:.4f}" if k == "audit_fuel" else f"{k} {v:.1f}" for k, v in row.items()), flush=True)
