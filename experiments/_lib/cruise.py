"""Synthetic cruise cycles (not test cycles), and a probe over kept policies.

As a script: each kept policy from SoC 0.28 on a cruise: 10 s standstill,
1 m/s^2 up to V km/h, 600 s at V, 1 m/s^2 down to 0, 10 s standstill. Prints the SoC at the start and
the end of the cruise, and at the end. usage: python experiments/_lib/cruise.py RUN_DIR..."""
from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

# where the cruise CSVs are written
OUT = os.environ.get("CRUISE_DIR", os.path.join(tempfile.gettempdir(), "phev_cruise"))


def cruise(v_kmh: float) -> tuple[str, int, int]:
    """The cruise cycle at v_kmh as a CSV (path), and the steps where its cruise starts and ends."""
    v = v_kmh / 3.6
    up = int(np.ceil(v / 1.0))
    sp = np.concatenate([np.zeros(10), np.minimum(np.arange(1, up + 1) * 1.0, v), np.full(600, v),
                         np.maximum(v - np.arange(1, up + 1) * 1.0, 0), np.zeros(10)])
    os.makedirs(OUT, exist_ok=True)
    path = f"{OUT}/cruise{v_kmh:g}.csv"
    with open(path, "w") as f:
        f.write("time_s,speed_mps\n" + "".join(f"{i},{x:.4f}\n" for i, x in enumerate(sp)))
    return path, 10 + up, 10 + up + 600


def main(argv: list[str]) -> None:
    import torch

    from phev_marl import cycles
    from phev_marl.sim.simulate import simulate
    from phev_marl.train.policy import load_controller

    torch.set_num_threads(1)
    for v in (90, 110, 120, 130):
        path, a, b = cruise(v)
        line = []
        for r in argv:
            soc = np.asarray(simulate(load_controller(r), cycles.load(path), 0.28, record=["soc"]).trace["soc"]).ravel()
            line.append(f"{soc[a]:.4f}->{soc[b]:.4f} end {soc[-1]:.4f}")
        print(f"{v} km/h:", " | ".join(line), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
