"""The charge-ceiling judging (protocol.md): each run's kept policy from SoC 0.25 / 0.28 / 0.30 on
A, the 12 audit orders; B, NEDC, US06, HWFET and a 130 km/h cruise; C (held out), Artemis rural and
urban and 125 and 135 km/h cruises. No test cycle. 
    python experiments/charge_ceiling/judge.py LABEL=RUN,RUN,... LABEL=...

The first label is the reference of the paired fuel; ``JUDGE_OUT=file.json`` keeps every case."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _lib.cruise import cruise  # noqa: E402
from _lib.selection import AUD, ci  # noqa: E402

SOC0 = np.array([0.25, 0.28, 0.30])


def sets() -> dict[str, list[str]]:
    """A: the 12 audit orders; B: NEDC, US06, HWFET, a 130 km/h cruise; C (held out): Artemis, 125 / 135 km/h cruises."""
    return {"A": AUD, "B": ["nedc", "us06", "hwfet", cruise(130)[0]],
            "C": ["artemis_rural", "artemis_urban", cruise(125)[0], cruise(135)[0]]}


def judge(run: str) -> dict:
    from phev_marl import cycles
    from phev_marl.sim.simulate import simulate
    from phev_marl.train.policy import load_controller, summary_of

    ctrl = load_controller(run)
    row = {}
    for key, cycs in sets().items():
        errs, fuels = [], []
        for c in cycs:
            for s in simulate(ctrl, cycles.load(c), SOC0, record="summary").summary:
                s = summary_of(s)
                errs.append(s["soc_error_pct"])
                fuels.append(s["fuel_total_corrected_l_per_100km"])
        row[f"{key}_err"] = max(errs)
        row[f"{key}_fuel"] = float(np.mean(fuels))
        row[f"{key}_errs"] = errs
    return row


def main(argv: list[str]) -> None:
    import torch

    torch.set_num_threads(1)
    res = {}
    for arg in argv:
        label, runs = arg.split("=", 1)
        res[label] = [judge(r) for r in runs.split(",")]
        for r, row in zip(runs.split(","), res[label]):
            print(label, r, " ".join(f"{k} {row[k]:.1f}" for k in ("A_err", "B_err", "C_err")),
                  f"A_fuel {row['A_fuel']:.4f}", flush=True)
    out = os.environ.get("JUDGE_OUT")
    if out:
        with open(out, "w") as f:
            json.dump(res, f)
    labels = list(res)
    for lab in labels:
        r = res[lab]
        cs_all = sum(max(x["A_err"], x["B_err"], x["C_err"]) <= 5.0 for x in r)
        cs_c = sum(x["C_err"] <= 5.0 for x in r)
        cs_a = sum(x["A_err"] <= 5.0 for x in r)
        print(f"{lab}: seeds CS in A+B+C {cs_all}/{len(r)}, in C {cs_c}/{len(r)}, in A {cs_a}/{len(r)}; "
              f"mean A fuel {np.mean([x['A_fuel'] for x in r]):.4f}")
    for lab in labels[1:]:
        d = [y["A_fuel"] - x["A_fuel"] for x, y in zip(res[labels[0]], res[lab])]
        print(f"paired A fuel {lab} - {labels[0]}: {ci(d)}")


if __name__ == "__main__":
    main(sys.argv[1:])
