"""Shared pieces of the selection studies: the validation and audit phase orders, and the selection
over snapshots x target shifts (the default's rule: snapshot and shift chosen together on the 12
validation orders x 3 SoCs) on the cases that ``validation_and_target/dstudy.py`` writes."""
from __future__ import annotations

import itertools
import os

import numpy as np


def name(p):
    return "learning_fixed" if p == (0, 1, 2, 3) else f"learning[{','.join(map(str, p))}]"


_W = [(0,1,2,3),(3,2,1,0),(1,3,0,2),(2,0,1,3),(3,1,0,2),(3,0,1,2),(0,3,2,1),(0,2,3,1),(2,1,0,3),(1,0,3,2),(3,1,2,0),(0,3,1,2)]
AUD = [name(p) for p in itertools.permutations(range(4)) if p not in _W]  # the 12 audit orders
W = [name(p) for p in _W]  # the default's 12 validation orders
S = ["0.25", "0.28", "0.3"]
D = ["0", "0.004", "0.008", "0.012"]


def sub(cases, cycles, d):
    """The cases of ``cycles`` x S at shift ``d``, keyed as the trainer's validation keys them."""
    return {f"{c}@{s}": {**cases[f"{c}@{s}|{d}"], "fuel_corrected_l_per_100km": cases[f"{c}@{s}|{d}"]["fuel_total_corrected_l_per_100km"]}
            for c in cycles for s in S}


def pick(rows, cycles):
    """(selection key, snapshot index, shift) of the best snapshot x shift on ``cycles``."""
    from phev_marl.train.trainer import selection_key  # the trainer's rule, imported when used

    best = None
    for i, r in enumerate(rows):
        for d in D:
            k = selection_key(sub(r["cases"], cycles, d))
            if best is None or k < best[0]:
                best = (k, i, d)
    return best


def ci(x):
    """Mean [95 % t-interval] as text."""
    from scipy import stats

    x = np.asarray(x)
    h = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return f"{x.mean():+.4f} [{x.mean() - h:+.4f}, {x.mean() + h:+.4f}]"


def snapshot_dir() -> str:
    """Where ``validation_and_target/hooked.py`` wrote the runs (``<dir>/hk/s<seed>``): ``$SNAPSHOT_DIR``."""
    return os.environ.get("SNAPSHOT_DIR", "/tmp/phev_snapshots")
