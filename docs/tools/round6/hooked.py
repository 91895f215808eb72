"""Experiment tool (not shipped): the default training of one seed, exactly as `phev-marl train seed=S`
(same composed config), saving at every validation the online actor and EMA averages of it at several
rates, so that selection rules can be compared post hoc on one and the same training.
usage: python hooked.py SEED OUTDIR"""
import sys, torch
from pathlib import Path
from phev_marl.train.config import default_config, validate
from phev_marl.train.trainer import Trainer
TAUS = (0.001, 0.003, 0.01)
seed, out = int(sys.argv[1]), Path(sys.argv[2])
cfg = default_config([f"seed={seed}", "trainer.progress=false"])
validate(cfg)
tr = Trainer(cfg, out)
L = tr.learner
live = {k: v for k, v in L.actor_net.state_dict().items() if v.is_floating_point()}
emas = {t: {k: v.detach().clone() for k, v in live.items()} for t in TAUS}
orig = L.update
def update(batch):
    r = orig(batch)
    with torch.no_grad():
        for t, e in emas.items():
            torch._foreach_lerp_(list(e.values()), [live[k] for k in e], t)
    return r
L.update = update
snaps = []
ov = tr.validate
def validate_hook(step):
    snaps.append({"episode": step, "frames": tr.frames, "online": {k: v.detach().clone() for k, v in live.items()},
                  **{f"ema{t}": {k: v.clone() for k, v in e.items()} for t, e in emas.items()}})
    torch.save(snaps, out / "snaps.pt")
    return ov(step)
tr.validate = validate_hook
tr.train()
print("done", tr.best["episode"])
