"""Draw the README's picture: every controller's same-SoC gap to DP on Table 8's cycles (SoC 0.28).

    python docs/tools/gap_figure.py docs/figures/systems/systems_runs.csv docs/figures/table8/compare.csv \
        docs/figures/systems/gap_to_dp.png

The learned systems come from ``systems_runs.csv`` (one row per run and case, written by
``docs/tools/systems_table.py``): a bar at the mean over the seeds, the 95 % Student-t interval
(``phev_marl.analysis.stats.mean_ci``) and one dot per seed. The baselines (rule-based, ECMS, adaptive
ECMS) come from ``compare.csv`` (``phev-marl compare``): one deterministic run each. DP is the zero line.
"""

from __future__ import annotations

import csv
import io
import sys
from collections import defaultdict

import numpy as np

CYCLES = [("learning[0,1,2,3]", "learning cycle"), ("udds", "UDDS"), ("wltc", "WLTC")]
BASELINES = [("rule", "rule-based"), ("aecms", "adaptive ECMS"), ("ecms", "ECMS (tuned per cycle)")]
SOC0 = 0.28


def _rows(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def gaps(runs_csv: str, compare_csv: str) -> tuple[list[str], dict[str, dict[str, list[float]]]]:
    """Controller names in drawing order, and per controller and cycle the same-SoC gaps (%) at SoC 0.28."""
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    learned: list[str] = []
    for r in _rows(runs_csv):
        if abs(float(r["initial_soc"]) - SOC0) > 1e-9:
            continue
        if r["system"] not in learned:
            learned.append(r["system"])
        out[r["system"]][r["cycle"]].append(float(r["gap_to_dp_same_soc_pct"]))
    names = dict(BASELINES)
    for r in _rows(compare_csv):
        if r["method"] in names and abs(float(r["initial_soc"]) - SOC0) <= 1e-9:
            out[names[r["method"]]][r["cycle"]].append(float(r["gap_to_dp_same_soc_pct"]))
    return learned + [label for _, label in BASELINES], out


def draw(runs_csv: str, compare_csv: str, png: str) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from phev_marl._io import write_bytes_if_changed
    from phev_marl.analysis.stats import mean_ci

    order, data = gaps(runs_csv, compare_csv)
    fig, axes = plt.subplots(1, len(CYCLES), figsize=(12, 4.2), sharey=True)
    colours = plt.get_cmap("tab10").colors
    for ax, (cycle, title) in zip(axes, CYCLES):
        for i, name in enumerate(order):
            v = np.asarray(data[name][cycle], dtype=float)
            if v.size == 0:
                continue
            c = colours[i % len(colours)]
            if v.size > 1:
                ci = mean_ci(v)
                ax.bar(i, ci.mean, color=c, alpha=0.55)
                ax.errorbar(i, ci.mean, yerr=[[ci.mean - ci.low], [ci.high - ci.mean]], color="k", capsize=4, lw=1.2)
                ax.scatter(np.full(v.size, i) + np.linspace(-0.18, 0.18, v.size), v, s=12, color="k", zorder=3)
            else:
                ax.bar(i, v[0], color=c, alpha=0.9, hatch="//", edgecolor="white")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_title(f"{title}, from SoC {SOC0}")
        ax.set_xticks(range(len(order)), order, rotation=35, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("same-SoC gap to DP [%]")
    fig.suptitle("Fuel above the DP optimum to the same end SoC: learned systems (5 seeds, mean, 95 % interval, "
                 "seeds) and baselines (hatched, one run)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    write_bytes_if_changed(png, buf.getvalue())
    print(png)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit("usage: python docs/tools/gap_figure.py RUNS_CSV COMPARE_CSV OUT_PNG")
    draw(*sys.argv[1:])
