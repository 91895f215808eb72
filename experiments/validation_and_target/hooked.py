"""The default training of one seed, exactly as ``phev-marl train seed=S`` (same composed config),
saving at every validation the online actor and exponential moving averages of it at several rates,
so that selection rules can be compared post hoc on one and the same training.

    python experiments/validation_and_target/hooked.py SEED OUTDIR    # OUTDIR = $SNAPSHOT_DIR/hk/sSEED
"""
from __future__ import annotations

import sys
from pathlib import Path

TAUS = (0.001, 0.003, 0.01)


def main(argv: list[str]) -> None:
    import torch

    from phev_marl.train.config import default_config, validate
    from phev_marl.train.trainer import Trainer

    seed, out = int(argv[0]), Path(argv[1])
    cfg = default_config([f"seed={seed}", "trainer.progress=false"])
    validate(cfg)
    tr = Trainer(cfg, out)
    learner = tr.learner
    live = {k: v for k, v in learner.actor_net.state_dict().items() if v.is_floating_point()}
    emas = {t: {k: v.detach().clone() for k, v in live.items()} for t in TAUS}
    orig = learner.update

    def update(batch):
        r = orig(batch)
        with torch.no_grad():
            for t, e in emas.items():
                torch._foreach_lerp_(list(e.values()), [live[k] for k in e], t)
        return r

    learner.update = update
    snaps = []
    validate_orig = tr.validate

    def validate_hook(step):
        snaps.append({"episode": step, "frames": tr.frames,
                      "online": {k: v.detach().clone() for k, v in live.items()},
                      **{f"ema{t}": {k: v.clone() for k, v in e.items()} for t, e in emas.items()}})
        torch.save(snaps, out / "snaps.pt")
        return validate_orig(step)

    tr.validate = validate_hook
    tr.train()
    print("done", tr.best["episode"])


if __name__ == "__main__":
    main(sys.argv[1:])
