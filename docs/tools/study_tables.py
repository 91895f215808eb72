"""The condensed per-setting tables of docs/reproduction.md, from the report's ``settings.csv`` files.

    python docs/tools/study_tables.py docs/figures/studies

For every study folder under the given report folder (``<report>/<study>/settings.csv``, as written by
``phev-marl report sweep_dir=A,B,... out=<report>``), prints one Markdown table: per setting the seeds,
the same-SoC gap to DP on UDDS and WLTC, the SoC-corrected fuel and the SoC error on WLTC, the
computation time CT and the convergence episode CE (mean [95 % t-interval] over the seeds; CE counts a
run that did not converge as its episode count). The numbers are the report's; nothing is recomputed.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

COLUMNS = (("gap_dp_same_soc_udds", "gap to DP, UDDS [%]", 1), ("gap_dp_same_soc_wltc", "gap to DP, WLTC [%]", 1),
           ("fe_corr_wltc", "corrected fuel, WLTC [L/100 km]", 3), ("soc_error_wltc", "SoC error, WLTC [%]", 1),
           ("ct_s", "CT [s]", 0), ("ce", "CE", 0))


def cell(row: dict, key: str, digits: int) -> str:
    try:
        m, lo, hi = float(row[key]), float(row[f"{key}_low"]), float(row[f"{key}_high"])
    except (KeyError, ValueError):
        return "-"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def main(argv: list[str]) -> int:
    root = Path(argv[0] if argv else "docs/figures/studies")
    for settings in sorted(root.glob("*/settings.csv")):
        rows = list(csv.DictReader(open(settings)))
        print(f"### {settings.parent.name}\n")
        print("| setting | seeds | not converged | " + " | ".join(c[1] for c in COLUMNS) + " |")
        print("|---" * (3 + len(COLUMNS)) + "|")
        for r in rows:
            print(f"| {r['setting']} | {r['seeds']} | {r['not converged']} | "
                  + " | ".join(cell(r, k, d) for k, _, d in COLUMNS) + " |")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
