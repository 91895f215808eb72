"""Write the Table 8 section of docs/results.md: the paper's columns beside ours.

    python docs/tools/results_tables.py docs/figures/table8/compare.csv > /tmp/tables.md

Ours come from the ``compare.csv`` that ``phev-marl compare`` writes; the paper's columns are copied
from Table 8 of Hua et al. (2023) (raw fuel; its saving is against its rule-based controller). Rows whose
``detail`` starts with ``OLD MODEL`` (learned policies trained on the first vehicle model, kept until they are
retrained) are printed with "(old model)" after the method and without savings, gap or rank.
"""

from __future__ import annotations

import csv
import sys

# (cycle, initial SoC) -> method -> (end SoC, SoC error %, fuel L/100 km, saving %), from the paper.
PAPER = {
    ("learning", 0.25): {"rule": (0.292, 16.72, 5.779, None), "ecms": (0.280, 12.04, 5.625, 2.67),
                         "single": (0.272, 8.80, 4.534, 21.55), "multi": (0.241, 3.60, 4.419, 23.54)},
    ("learning", 0.28): {"rule": (0.306, 9.11, 5.357, None), "ecms": (0.280, 0.04, 4.598, 14.17),
                         "single": (0.305, 8.93, 4.547, 15.12), "multi": (0.271, 3.21, 4.450, 16.93)},
    ("learning", 0.30): {"rule": (0.312, 4.10, 5.027, None), "ecms": (0.280, 6.63, 3.926, 21.89),
                         "single": (0.328, 9.33, 4.534, 9.81), "multi": (0.286, 4.67, 4.418, 12.11)},
    ("udds", 0.25): {"rule": (0.307, 22.88, 5.368, None), "ecms": (0.298, 19.36, 5.077, 5.42),
                     "single": (0.262, 4.80, 4.43, 17.47), "multi": (0.261, 4.40, 4.351, 18.95)},
    ("udds", 0.28): {"rule": (0.322, 14.93, 4.916, None), "ecms": (0.298, 6.57, 3.899, 20.69),
                     "single": (0.292, 4.29, 4.43, 9.89), "multi": (0.29, 3.57, 4.306, 12.41)},
    ("udds", 0.30): {"rule": (0.330, 10.00, 4.573, None), "ecms": (0.298, 0.53, 4.423, 3.27),
                     "single": (0.312, 4.00, 4.431, 3.10), "multi": (0.310, 3.33, 4.327, 5.37)},
    ("wltc", 0.25): {"rule": (0.315, 26.08, 4.990, None), "ecms": (0.281, 12.44, 4.518, 9.45),
                     "single": (0.261, 4.40, 4.324, 13.34), "multi": (0.246, 1.60, 4.155, 16.73)},
    ("wltc", 0.28): {"rule": (0.321, 14.50, 4.640, None), "ecms": (0.281, 0.40, 4.205, 9.38),
                     "single": (0.293, 4.64, 4.324, 6.82), "multi": (0.292, 4.29, 4.148, 10.61)},
    ("wltc", 0.30): {"rule": (0.324, 7.90, 4.413, None), "ecms": (0.281, 6.30, 3.501, 20.67),
                     "single": (0.314, 4.67, 4.325, 1.99), "multi": (0.304, 1.33, 4.162, 5.68)},
}
LABEL = {"rule": "Rule-based", "ecms": "ECMS (bisection-tuned s)", "aecms": "Adaptive ECMS", "dp": "DP optimum",
         "single": "Single-agent", "joint": "Joint-action", "multi": "Multi-agent"}
TITLE = {"learning": "(a) Learning cycle (phases in the fixed order 1, 2, 3, 4: `learning[0,1,2,3]`)",
         "udds": "(b) UDDS", "wltc": "(c) WLTC (class 3b)"}
HEADER = ("| Initial SoC | Method | Paper: end SoC | Paper: SoC error (%) | Paper: fuel (L/100 km) | Paper: saving (%) "
          "| Ours: end SoC | Ours: SoC error (%) | Ours: fuel (L/100 km) | Ours: DP to the same end SoC (L/100 km) "
          "| Ours: same-SoC gap to DP (%) | Ours: corrected fuel (L/100 km) "
          "| Ours: saving (%) | Ours: corrected saving (%) | Ours: corrected gap to DP (%) | Ours: rank |")


def _fmt(x, digits: int = 3) -> str:
    return "–" if x in (None, "", "nan") else f"{float(x):.{digits}f}"


def _old(r: dict) -> bool:
    return str(r.get("detail", "")).startswith("OLD MODEL")


def tables(rows: list[dict]) -> str:
    n_methods = len({r["method"] for r in rows if not _old(r)})
    out = []
    for cyc in ("learning", "udds", "wltc"):
        out += [f"### {TITLE[cyc]}", "", HEADER, "|" + "---|" * 16]
        for soc in (0.25, 0.28, 0.30):
            paper = PAPER[(cyc, soc)]
            for r in rows:
                if r["cycle"].split("[")[0] != cyc or abs(float(r["initial_soc"]) - soc) > 1e-9:
                    continue
                p = paper.get(r["method"])
                pe = (_fmt(p[0]), _fmt(p[1], 2), _fmt(p[2]), _fmt(p[3], 2)) if p else ("(not in paper)", "", "", "")
                label = LABEL[r["method"]] + (" (old model)" if _old(r) else "")
                rank = "–" if _old(r) else f"{r['rank']} (of {n_methods})"
                out.append(f"| {soc:.2f} | {label} | {' | '.join(pe)} | {_fmt(r['soc_end'])} "
                           f"| {_fmt(r['soc_error_pct'], 2)} | {_fmt(r['fuel_l_per_100km'])} "
                           f"| {_fmt(r.get('fuel_dp_same_soc_l_per_100km'))} | {_fmt(r.get('gap_to_dp_same_soc_pct'), 2)} "
                           f"| {_fmt(r['fuel_corrected_l_per_100km'])} | {_fmt(r['saving_pct'], 2)} "
                           f"| {_fmt(r['saving_corrected_pct'], 2)} | {_fmt(r['gap_to_dp_pct'], 2)} "
                           f"| {rank} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    with open(sys.argv[1], newline="") as fh:
        print(tables(list(csv.DictReader(fh))))
