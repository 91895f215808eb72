"""Report figures (matplotlib, Agg backend, PNG): the analogues of the paper's Figs. 7-11.

* :func:`plot_rewards_by_setting`: total episode reward per setting in one axes, mean over seeds
  with its 95 % t band (Figs. 7a, 8a/8c and 9: the average reward of each group).
* :func:`plot_indicators`: CT, CE and FE per setting as bars with 95 % intervals and one dot per
  seed (Figs. 7b and 8b, computation time, with CE and FE beside it).
* :func:`plot_sensitivity`: the sensitivity level ``L_s`` (eq. 27) of each indicator per parameter
  group as bars, ours (with the interval of the per-seed ``L_s``) beside the paper's (Table 6).
* :func:`plot_soc_traces`: SoC over time on one test cycle for the best and the worst seed of a
  sweep (by the same-SoC gap to DP), beside the DP optimum's trace.
* :func:`plot_agent_curves`: one panel per setting with the learning curves of both agents, mean
  over seeds with its band and each seed as a thin line (Fig. 10 for R_rel = 0 ... 0.8, Fig. 11 for
  the subset 0, 0.2, 0.6).

Only finished (``ok``) jobs are drawn. The figures are deterministic for a given sweep, so a
re-run of the report writes identical files.

Example:
    >>> from phev_marl.analysis.sweep import read_sweep
    >>> sweep = read_sweep("multirun/relevance_ratio/2026-12-13_17-00-00")  # doctest: +SKIP
    >>> plot_agent_curves(sweep, "report/fig10_agent_curves.png")  # doctest: +SKIP
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from phev_marl._io import write_bytes_if_changed
from phev_marl.analysis.stats import mean_ci, t_quantile
from phev_marl.analysis.sweep import Sweep

__all__ = ["plot_rewards_by_setting", "plot_indicators", "plot_agent_curves", "plot_sensitivity", "plot_soc_traces",
           "mean_band"]

_DPI = 100


def _plt():  # noqa: ANN202 - matplotlib's pyplot module
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:  # noqa: ANN001 - a matplotlib Figure
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    plt.close(fig)
    p = Path(path)
    write_bytes_if_changed(p, buf.getvalue())
    return p


def mean_band(curves: Sequence[np.ndarray], level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episode-wise mean and t interval of several seeds' curves (cut to the shortest).

    Returns:
        ``(mean, low, high)``; with one curve ``low`` and ``high`` equal the mean.

    Example:
        >>> m, lo, hi = mean_band([np.array([1.0, 2.0]), np.array([3.0, 4.0])])
        >>> m.tolist()
        [2.0, 3.0]
    """
    if not curves:
        e = np.empty(0)
        return e, e, e
    n = min(c.size for c in curves)
    a = np.stack([np.asarray(c[:n], dtype=float) for c in curves])
    m = a.mean(axis=0)
    if a.shape[0] < 2:
        return m, m, m
    half = t_quantile(0.5 + level / 2.0, a.shape[0] - 1) * a.std(axis=0, ddof=1) / math.sqrt(a.shape[0])
    return m, m - half, m + half


def _ok_by_setting(sweep: Sweep, settings: Sequence[str] | None = None) -> dict[str, list]:
    groups = {lab: [j for j in jobs if j.ok and j.curves] for lab, jobs in sweep.settings().items()}
    if settings is not None:
        groups = {lab: groups[lab] for lab in settings if lab in groups}
    return {lab: jobs for lab, jobs in groups.items() if jobs}


def plot_rewards_by_setting(sweep: Sweep, path: str | Path, level: float = 0.95) -> Path | None:
    """Total episode reward per setting, mean over seeds with its band (Figs. 7a, 8, 9).

    Returns:
        The PNG path, or None when no finished job has a curve.
    """
    groups = _ok_by_setting(sweep)
    if not groups:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (lab, jobs) in enumerate(groups.items()):
        m, lo, hi = mean_band([j.total_curve for j in jobs], level)
        ep = np.arange(1, m.size + 1)
        color = f"C{i % 10}"
        ax.plot(ep, m, color=color, lw=1.5, label=f"{lab} (n={len(jobs)})")
        if len(jobs) > 1:
            ax.fill_between(ep, lo, hi, color=color, alpha=0.2, lw=0)
    ax.set_xlabel("episode")
    ax.set_ylabel("total episode reward (sum over agents)")
    ax.set_title(f"{sweep.name}: reward per setting, mean over seeds, {level:.0%} band")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def plot_indicators(sweep: Sweep, path: str | Path, fe_cycle: str | None = None, level: float = 0.95) -> Path | None:
    """CT, CE, FE and (where the runs logged it) the same-SoC gap to DP per setting: bars of the mean
    over seeds, t-interval whiskers, seed dots (Figs. 7b, 8b).

    Returns:
        The PNG path, or None when no job finished.
    """
    settings = [lab for lab, jobs in sweep.settings().items() if any(j.ok for j in jobs)]
    if not settings:
        return None
    cycle = fe_cycle if fe_cycle is not None else (sweep.eval_cycles[0] if sweep.eval_cycles else None)
    plt = _plt()
    groups = sweep.settings()
    panels = ["ct", "ce", "fe"]
    if any(math.isfinite(j.indicator("gap", cycle)) for js in groups.values() for j in js if j.ok):
        panels.append("gap")
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 4))
    names = {"ct": "computation time CT [s]", "ce": "convergence episode CE",
             "fe": f"corrected fuel FE on {cycle} [L/100 km]", "gap": f"same-SoC gap to DP on {cycle} [%]"}
    if any(j.ok and j.ce is None for j in sweep.jobs):
        names["ce"] += "\n(hatched: some seeds not converged, counted as their episodes)"
    for ax, ind in zip(axes, panels):
        for i, lab in enumerate(settings):
            vals = [j.indicator(ind, cycle) for j in groups[lab] if j.ok]
            vals = [v for v in vals if math.isfinite(v)]
            if not vals:
                continue
            ci = mean_ci(vals, level)
            censored = ind == "ce" and any(j.ce is None for j in groups[lab] if j.ok)
            ax.bar(i, ci.mean, color=f"C{i % 10}", alpha=0.6, hatch="//" if censored else None)
            if ci.n > 1:
                ax.errorbar(i, ci.mean, yerr=[[ci.mean - ci.low], [ci.high - ci.mean]], color="k", capsize=4)
            ax.plot(np.full(len(vals), i) + np.linspace(-0.15, 0.15, len(vals)), vals, "k.", ms=4)
        ax.set_xticks(range(len(settings)))
        ax.set_xticklabels([s.split("=")[-1] if s.count("=") == 1 else s for s in settings], rotation=30,
                           ha="right", fontsize=8)
        ax.set_title(names[ind], fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    key = sweep.swept_keys[0] if len(sweep.swept_keys) == 1 else ", ".join(sweep.swept_keys)
    fig.suptitle(f"{sweep.name}: indicators per setting ({key}); bars mean, whiskers {level:.0%} t interval")
    fig.tight_layout()
    return _save(fig, path)


def plot_agent_curves(sweep: Sweep, path: str | Path, settings: Sequence[str] | None = None,
                      level: float = 0.95) -> Path | None:
    """One panel per setting with both agents' learning curves (Figs. 10 and 11).

    Args:
        sweep: the sweep (usually ``experiment=relevance_ratio``).
        path: the PNG to write.
        settings: the settings to draw, in order (None: all); absent ones are skipped.
        level: level of the band over seeds.

    Returns:
        The PNG path, or None when none of the settings has a finished job.
    """
    groups = _ok_by_setting(sweep, settings)
    if not groups:
        return None
    agents = sweep.agents
    plt = _plt()
    n = len(groups)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False)
    for ax, (lab, jobs) in zip(axes.ravel(), groups.items()):
        for k, agent in enumerate(agents):
            curves = [j.curves[agent] for j in jobs if agent in j.curves]
            if not curves:
                continue
            color = f"C{k % 10}"
            for c in curves:
                ax.plot(np.arange(1, c.size + 1), c, color=color, lw=0.5, alpha=0.35)
            m, lo, hi = mean_band(curves, level)
            ep = np.arange(1, m.size + 1)
            ax.plot(ep, m, color=color, lw=1.6, label=f"agent {agent}")
            if len(curves) > 1:
                ax.fill_between(ep, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set_title(f"{lab} (n={len(jobs)})", fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel("episode reward")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{sweep.name}: learning curves of each agent (thin: seeds; thick: mean, {level:.0%} band)")
    fig.tight_layout()
    return _save(fig, path)



def plot_sensitivity(groups: Sequence, path: str | Path, paper: dict | None = None) -> Path | None:
    """Table 6 as bars: ``L_s`` (eq. 27, %) of CT, CE and FE for each parameter group.

    Args:
        groups: :class:`~phev_marl.analysis.sensitivity.GroupSensitivity` per sweep.
        path: the PNG to write.
        paper: ``{group: {indicator: (worst, best, L_s)}}`` (the paper's Table 6) for hatched bars.

    Returns:
        The PNG path, or None without groups.
    """
    if not groups:
        return None
    plt = _plt()
    inds = ("ct", "ce", "fe")
    fig, axes = plt.subplots(1, len(inds), figsize=(13, 4))
    width = 0.38
    for ax, ind in zip(axes, inds):
        for i, g in enumerate(groups):
            sens = g.indicators.get(ind)
            if sens is not None and math.isfinite(sens.ls_pct):
                ax.bar(i - width / 2, sens.ls_pct, width, color=f"C{i % 10}", alpha=0.7,
                       label="ours" if i == 0 else None)
                ci = sens.ls_per_seed
                if ci.n > 1 and math.isfinite(ci.low):
                    ax.errorbar(i - width / 2, ci.mean, yerr=[[ci.mean - ci.low], [ci.high - ci.mean]], color="k",
                                capsize=4, fmt="o", ms=3)
            p = (paper or {}).get(g.name, {}).get(ind)
            if p is not None and p[2] is not None:
                ax.bar(i + width / 2, p[2], width, color=f"C{i % 10}", alpha=0.3, hatch="//",
                       label="paper" if i == 0 else None)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([g.name for g in groups], rotation=20, ha="right", fontsize=8)
        ax.set_title(f"L_s of {ind.upper()} [%]", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:  # e.g. CE when no run converged: L_s is undefined
            ax.text(0.5, 0.5, "undefined (no finite L_s)", ha="center", va="center", transform=ax.transAxes,
                    fontsize=9)
    fig.suptitle("Sensitivity level L_s per parameter group (eq. 27; dot and whiskers: per-seed L_s, mean and 95 % t "
                 "interval; hatched: the paper's Table 6)")
    fig.tight_layout()
    return _save(fig, path)


def plot_soc_traces(traces: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, title: str) -> Path | None:
    """SoC over time, one line per entry of ``traces`` (``{label: (time_s, soc)}``).

    Returns:
        The PNG path, or None without traces.
    """
    if not traces:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (label, (t, soc)) in enumerate(traces.items()):
        ax.plot(t, soc, color="k" if label.startswith("DP") else f"C{i % 10}", lw=1.2, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("SoC")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, path)
