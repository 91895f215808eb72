"""Table 8 over seeds: every trained run on the nine cases, the same-SoC gap to DP, means with intervals.

    python docs/tools/systems_table.py out=docs/figures/systems baselines=docs/figures/table8/compare.csv \
        "multi-agent IDDPG=RUN,RUN,..." "multi-agent MADDPG=RUN,..." "single-agent=RUN,..." "joint=RUN,..."
    python docs/tools/systems_table.py out=... baselines=... cycles=nedc,artemis_urban,hwfet,us06 socs=0.28 "IDDPG=RUN,..."

Each ``label=run_dir,...`` argument is one system with one finished ``phev-marl train`` run per seed.
Every run's kept (best-validated) policy drives the learning cycle (fixed order), UDDS and WLTC from SoC
0.25, 0.28 and 0.30 (Table 8's nine cases); its raw fuel (with starts) is set against the DP optimum
from the same initial SoC to the run's own end SoC (``phev_marl.control.dp.dp_fuel_to_end_soc``, the
same function as ``phev-marl compare``). ``baselines=`` is a ``compare.csv`` with the rule-based,
ECMS, adaptive-ECMS and DP rows of the same cases. Writes ``<out>/systems_runs.csv`` (one row per
run and case), ``<out>/systems.md`` (per system and case: mean [95 % t-interval], median and worst
seed of the gap, SoC error, how many seeds are charge-sustaining and beat rule-based) and prints
the verdicts on the paper's claims (Welch intervals of the difference of the mean gaps). ``cycles=`` and
``socs=`` replace the nine cases by every cycle (shipped names, ``learning_fixed``) from every SoC; the
verdicts are taken on each cycle but the learning cycle, from SoC 0.28 (or the first SoC given).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import sys
from pathlib import Path

from phev_marl import cycles as cycles_mod
from phev_marl.analysis.stats import format_ci, mean_ci, verdict_compare
from phev_marl.control.dp import dp_fuel_to_end_soc
from phev_marl.sim import simulate
from phev_marl.sim.metrics import gap_to_optimum_pct
from phev_marl.train.policy import load_controller

CYCLES, SOCS = ("learning_fixed", "udds", "wltc"), (0.25, 0.28, 0.30)
CASES = [(c, s) for c in CYCLES for s in SOCS]  # Table 8's nine; main() replaces them with cycles= and socs=
CS_LIMIT_PCT = 5.0  # SoC error (eq. 28) that still counts as charge-sustaining


def _cycle_name(name: str) -> str:
    return "learning[0,1,2,3]" if name == "learning_fixed" else name


def evaluate(run_dir: str, dp_cache: dict) -> list[dict]:
    ctrl = load_controller(run_dir)
    rows = []
    for cyc, soc0 in CASES:
        cycle = cycles_mod.load(cyc) if cyc != "learning_fixed" else cycles_mod.learning_cycle_fixed()
        s = simulate(ctrl, cycle, soc0).summary
        key = (cyc, soc0, round(float(s["soc_end"]), 6))
        if key not in dp_cache:
            dp_cache[key] = dp_fuel_to_end_soc(cycle, soc0, float(s["soc_end"]))
        rows.append({"run_dir": run_dir, "cycle": _cycle_name(cyc), "initial_soc": soc0,
                     "fuel_total_l_per_100km": s["fuel_total_l_per_100km"],
                     "fuel_total_corrected_l_per_100km": s["fuel_total_corrected_l_per_100km"],
                     "soc_end": s["soc_end"], "soc_error_pct": s["soc_error_pct"],
                     "engine_starts_per_km": s["engine_starts_per_km"], "fuel_dp_same_soc_l_per_100km": dp_cache[key],
                     "gap_to_dp_same_soc_pct": gap_to_optimum_pct(s["fuel_total_l_per_100km"], dp_cache[key])})
    return rows


def main(argv: list[str]) -> int:
    out = Path("systems")
    baselines: dict[tuple[str, float, str], dict] = {}
    systems: dict[str, list[str]] = {}
    chosen_cycles, chosen_socs = CYCLES, SOCS
    for arg in argv:
        key, value = arg.split("=", 1)
        if key == "out":
            out = Path(value)
        elif key == "cycles":
            chosen_cycles = tuple(c for c in value.split(",") if c)
        elif key == "socs":
            chosen_socs = tuple(float(x) for x in value.split(",") if x)
        elif key == "baselines":
            for r in csv.DictReader(open(value)):
                baselines[(r["cycle"], round(float(r["initial_soc"]), 6), r["method"])] = r
        else:
            systems[key] = [d for d in value.split(",") if d]
    CASES[:] = [(c, x) for c in chosen_cycles for x in chosen_socs]
    verdict_soc = 0.28 if 0.28 in chosen_socs else chosen_socs[0]
    verdict_cycles = [_cycle_name(c) for c in chosen_cycles if c != "learning_fixed"]
    out.mkdir(parents=True, exist_ok=True)
    dp_cache: dict = {}
    rows: list[dict] = []
    for label, dirs in systems.items():
        for seed, d in enumerate(dirs):
            for r in evaluate(d, dp_cache):
                rows.append({"system": label, "seed_index": seed, **r})
            print(f"evaluated {label} {d}", file=sys.stderr)
    cols = list(rows[0])
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    w.writerows(rows)
    (out / "systems_runs.csv").write_text(buf.getvalue())

    def cell(label: str, cyc: str, soc0: float, key: str) -> list[float]:
        return [float(r[key]) for r in rows if r["system"] == label and r["cycle"] == cyc and r["initial_soc"] == soc0]

    md = ["# Table 8 over seeds: same-SoC gap to DP per system and case", "",
          "Per system and case: the same-SoC gap to DP, mean [95 % t-interval] over the seeds, median and worst "
          "seed; the worst SoC error (eq. 28); how many seeds end charge-sustaining (SoC error <= 5 %) and how "
          "many beat rule-based on the same-SoC gap. Baselines: one deterministic run each.", "",
          "| cycle | SoC0 | system | gap to DP [%] | median | worst | worst SoC error [%] | CS seeds | beat rule-based |",
          "|---|---|---|---|---|---|---|---|---|"]
    for cyc, soc0 in CASES:
        name = _cycle_name(cyc)
        rule = baselines.get((name, soc0, "rule"))
        for method in ("rule", "ecms", "aecms", "dp"):
            b = baselines.get((name, soc0, method))
            if b is not None:
                md.append(f"| {name} | {soc0:.2f} | {method} | {float(b['gap_to_dp_same_soc_pct']):.1f} | | | "
                          f"{float(b['soc_error_pct']):.1f} | | |")
        for label in systems:
            gaps, errs = cell(label, name, soc0, "gap_to_dp_same_soc_pct"), cell(label, name, soc0, "soc_error_pct")
            cs = sum(e <= CS_LIMIT_PCT for e in errs)
            beat = "-" if rule is None else str(sum(g < float(rule["gap_to_dp_same_soc_pct"]) for g in gaps))
            md.append(f"| {name} | {soc0:.2f} | {label} | {format_ci(mean_ci(gaps), 1)} | {statistics.median(gaps):.1f} | "
                      f"{max(gaps):.1f} | {max(errs):.1f} | {cs}/{len(errs)} | {beat}/{len(gaps)} |")
    md += ["", f"## Verdicts ({', '.join(verdict_cycles)} from SoC {verdict_soc:.2f}, same-SoC gap to DP; "
           "Welch 95 % interval)", ""]
    labels = list(systems)
    for cyc in verdict_cycles:
        for i, a in enumerate(labels):
            for b in labels[i + 1:]:
                v = verdict_compare(cell(a, cyc, verdict_soc, "gap_to_dp_same_soc_pct"),
                                    cell(b, cyc, verdict_soc, "gap_to_dp_same_soc_pct"),
                                    name_a=a, name_b=b, higher_is_better=False, what=f"the same-SoC gap on {cyc}")
                md.append(f"- {v.text}")
        for method in ("rule", "ecms", "aecms"):
            base = baselines.get((cyc, verdict_soc, method))
            if base is None:
                continue
            ref = float(base["gap_to_dp_same_soc_pct"])
            for a in labels:
                ci = mean_ci(cell(a, cyc, verdict_soc, "gap_to_dp_same_soc_pct"))
                verdict = ("holds" if ci.high < ref else "does not hold" if ci.low > ref else "not distinguishable")
                md.append(f"- {a} beats {method} ({ref:.1f} %) on {cyc}: {verdict} (mean {ci.mean:.1f} % "
                          f"[{ci.low:.1f}, {ci.high:.1f}])")
    text = "\n".join(md) + "\n"
    (out / "systems.md").write_text(text)
    print(text)
    return 0 if all(math.isfinite(float(r["gap_to_dp_same_soc_pct"])) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
