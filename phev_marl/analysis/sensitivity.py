"""Sensitivity level ``L_s`` of eq. 27 with a PCA projection of each parameter group (Table 6).

Eq. 27 of the paper::

    L_s = |y_best - y_worst| * ||x_best||_2 / (y_best * ||x_best - x_worst||_2) * 100 %

``y`` is an indicator where lower is better (computation time CT in s, convergence episodes CE,
fuel economy FE in L/100 km), ``y_best`` / ``y_worst`` its best and worst value over the group's
settings, and ``x`` the settings projected onto one dimension by PCA. The paper does not say how
the settings are scaled before PCA nor where the origin of the projection lies, and eq. 27 depends
on both (``||x_best||``). This module fixes them as follows:

1. **Transform.** Each varied parameter whose settings are all positive and span at least a factor
   of 10 is taken as ``log10`` (learning rates ``1e-5 .. 1e-3``, OU ``theta`` ``1e-4 .. 1e-3``);
   the others stay linear (critic depth ``2 .. 7``, OU ``sigma`` ``0.2 .. 0.5``).
2. **Standardise.** Each transformed column is centred and divided by its standard deviation
   (``ddof=0``) over the group's settings, so no unit dominates. A constant column is dropped.
3. **PCA.** The first right-singular vector ``v1`` of the standardised matrix (numpy SVD) is the
   projection direction; its sign is chosen so that its largest-magnitude loading is positive
   (larger settings project further along the axis). The scores are ``s = Z @ v1``.
4. **Origin and scale.** The scores are mapped to ``x = 1 + (s - min s) / (max s - min s)``: the
   lowest setting along the axis sits at 1, the highest at 2. Without this step a centred PCA score
   puts the group mean at 0, and a best setting near the mean would get ``L_s ~ 0`` whatever the
   indicator does. With it, ``||x_best|| / ||x_best - x_worst||`` is at least 1 and grows when best
   and worst are close along the axis (a large change of ``y`` for a small change of the settings).

With several seeds the indicator of a setting is its mean over the seeds (best = lowest mean,
worst = highest); ``L_s`` is also computed seed by seed (best and worst within that seed) to give a
95 % interval, and the best-vs-worst difference gets a Welch interval: when it includes zero, the
ranking of that indicator is not settled by the data.

Example:
    >>> x = project_1d([[2.0], [3.0], [4.0]], ["agent.critic_depth"]).x
    >>> x.tolist()
    [1.0, 1.5, 2.0]
    >>> round(sensitivity_level(8.0, 12.0, x[1], x[2]), 6)  # best depth 3 (CT 8 s), worst depth 4 (12 s)
    150.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from phev_marl.analysis.stats import MeanCI, format_ci, mean_ci, welch_diff_ci
from phev_marl.analysis.sweep import Sweep, markdown_table

__all__ = [
    "INDICATORS",
    "PAPER_TABLE6",
    "STUDY_GROUPS",
    "Projection",
    "IndicatorSensitivity",
    "GroupSensitivity",
    "sensitivity_level",
    "project_1d",
    "group_sensitivity",
    "table6_markdown",
    "table6_rows",
    "paper_implied_ratio",
]

INDICATORS: dict[str, str] = {
    "ct": "Computation time (CT) [s]",
    "ce": "Convergence episodes (CE)",
    "fe": "Fuel economy (FE) [L/100 km]",
}
"""The three indicators of Table 6 (lower is better for each)."""

STUDY_GROUPS: dict[str, str] = {
    "critic_depth": "Networks layers (Group1)",
    "learning_rate": "Learning rate (Group2)",
    "ou_noise": "Policy noise (Group3)",
}
"""Sweep name (``run_name`` of the ``experiment=`` preset) -> the paper's row label in Table 6."""

PAPER_TABLE6: dict[str, dict[str, tuple[float | None, float | None, float | None]]] = {
    # group: indicator -> (worst, best, L_s %), the paper's Table 6 ("-": not reported)
    "critic_depth": {"ct": (3069.40, 2833.40, 7.90), "ce": (33, 20, 59), "fe": (4.876, 4.665, 1.430)},
    "learning_rate": {"ct": (3456.10, 2434.72, 33.124), "ce": (50, 20, 118), "fe": (4.726, 4.547, 6.186)},
    "ou_noise": {"ct": (None, None, None), "ce": (68, 30, 89.566), "fe": (4.689, 4.547, 1.397)},
}
"""The paper's Table 6: ``{group: {indicator: (worst, best, L_s in %)}}``."""


def sensitivity_level(y_best: float, y_worst: float, x_best: float | Sequence[float] | np.ndarray,
                      x_worst: float | Sequence[float] | np.ndarray) -> float:
    """Eq. 27: ``|y_best - y_worst| * ||x_best|| / (y_best * ||x_best - x_worst||) * 100`` (in %).

    Args:
        y_best: indicator value of the best setting (must be non-zero).
        y_worst: indicator value of the worst setting.
        x_best: projected best setting (a scalar or a vector).
        x_worst: projected worst setting.

    Returns:
        ``L_s`` in percent; NaN when ``y_best`` is 0 or not finite (or nothing changes); ``inf``
        when ``x_best == x_worst`` but ``y_best != y_worst`` (two settings that share a projected
        value, e.g. learning-rate Groups 2.3 and 2.4, which PC1 cannot tell apart).

    Example:
        >>> sensitivity_level(20.0, 33.0, 1.0, 2.0)
        65.0
    """
    xb = np.atleast_1d(np.asarray(x_best, dtype=float))
    xw = np.atleast_1d(np.asarray(x_worst, dtype=float))
    if xb.shape != xw.shape:
        raise ValueError(f"x_best and x_worst must have the same shape, got {xb.shape} and {xw.shape}; "
                         "project both settings with the same projection.")
    dx = float(np.linalg.norm(xb - xw))
    if not (math.isfinite(y_best) and math.isfinite(y_worst)) or y_best == 0:
        return float("nan")
    if dx == 0:  # best and worst project to the same point: a change of y for no change of x
        return float("nan") if y_best == y_worst else float("inf")
    return abs(y_best - y_worst) * float(np.linalg.norm(xb)) / (abs(y_best) * dx) * 100.0


@dataclass(frozen=True)
class Projection:
    """The 1-D PCA projection of a group's settings (see the module docstring).

    Attributes:
        keys: the parameter names (columns), e.g. ``("agent.actor_lr", "agent.critic_lr")``.
        transforms: ``"log10"`` or ``"linear"`` per key.
        direction: PC1 loadings over the kept (non-constant) columns.
        kept: keys of the kept columns.
        scores: centred PC1 scores, one per setting.
        x: the scores mapped to [1, 2], one per setting (what eq. 27 uses).
        explained: fraction of the standardised variance on PC1.
    """

    keys: tuple[str, ...]
    transforms: tuple[str, ...]
    direction: np.ndarray
    kept: tuple[str, ...]
    scores: np.ndarray
    x: np.ndarray
    explained: float


def project_1d(settings: Sequence[Sequence[float]] | np.ndarray, keys: Sequence[str]) -> Projection:
    """Project a group's settings (one row per setting, one column per parameter) onto [1, 2].

    Raises:
        ValueError: for a non-2-D matrix, a column count that differs from ``keys``, non-finite
            values, fewer than 2 settings, or settings that are all identical.

    Example:
        >>> p = project_1d([[1e-4, 1e-4], [1e-3, 1e-3], [1e-2, 1e-2]], ["agent.actor_lr", "agent.critic_lr"])
        >>> p.transforms, p.x.round(6).tolist()
        (('log10', 'log10'), [1.0, 1.5, 2.0])
    """
    X = np.asarray(settings, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(keys):
        raise ValueError(f"settings must be a 2-D array with one column per key ({len(keys)} keys: {list(keys)}), "
                         f"got shape {X.shape}.")
    if X.shape[0] < 2:
        raise ValueError(f"at least 2 settings are needed to project a group, got {X.shape[0]}; sweep a parameter.")
    if not np.all(np.isfinite(X)):
        raise ValueError("settings hold a non-finite value; check the sweep's configs.")
    transforms: list[str] = []
    T = X.copy()
    for j in range(X.shape[1]):
        col = X[:, j]
        if np.all(col > 0) and col.max() / col.min() >= 10.0:
            T[:, j] = np.log10(col)
            transforms.append("log10")
        else:
            transforms.append("linear")
    sd = T.std(axis=0)
    keep = sd > 1e-12 * np.maximum(1.0, np.abs(T).max(axis=0))
    if not keep.any():
        raise ValueError(f"all settings of {list(keys)} are identical; nothing to project.")
    Z = (T[:, keep] - T[:, keep].mean(axis=0)) / sd[keep]
    _, s, vt = np.linalg.svd(Z, full_matrices=False)
    v = vt[0].copy()
    if v[int(np.argmax(np.abs(v) - 1e-12 * np.arange(v.size)))] < 0:  # first of the largest loadings positive
        v = -v
    scores = Z @ v
    span = float(scores.max() - scores.min())
    x = 1.0 + (scores - scores.min()) / span if span > 0 else np.ones_like(scores)
    explained = float(s[0] ** 2 / np.sum(s ** 2)) if np.sum(s ** 2) > 0 else float("nan")
    return Projection(keys=tuple(keys), transforms=tuple(transforms), direction=v,
                      kept=tuple(k for k, m in zip(keys, keep) if m), scores=scores, x=x, explained=explained)


@dataclass(frozen=True)
class IndicatorSensitivity:
    """``L_s`` of one indicator in one group.

    Attributes:
        indicator: ``ct``, ``ce`` or ``fe``.
        best: setting label with the lowest mean; ``worst``: with the highest.
        y_best: mean of the best setting over its seeds (with interval ``ci_best``).
        y_worst: mean of the worst setting (``ci_worst``).
        ls_pct: eq. 27 on the means, in %.
        ls_per_seed: ``L_s`` computed within each seed, with its interval.
        settled: True when the Welch interval of ``worst - best`` excludes zero.
        censored: number of jobs whose CE is "not converged" (counted as their episode count).
    """

    indicator: str
    best: str | None
    worst: str | None
    y_best: float
    y_worst: float
    ci_best: MeanCI | None
    ci_worst: MeanCI | None
    ls_pct: float
    ls_per_seed: MeanCI
    settled: bool
    censored: int = 0


@dataclass(frozen=True)
class GroupSensitivity:
    """Table 6 for one parameter group (one sweep).

    Attributes:
        name: the sweep's name (``critic_depth``, ``learning_rate``, ``ou_noise`` or another).
        projection: the 1-D projection of the settings.
        settings: setting labels in projection order.
        indicators: ``{indicator: IndicatorSensitivity}``.
        fe_cycle: the evaluation cycle of FE (SoC-corrected fuel).
    """

    name: str
    projection: Projection
    settings: tuple[str, ...]
    indicators: dict[str, IndicatorSensitivity] = field(default_factory=dict)
    fe_cycle: str | None = None


def _per_setting(sweep: Sweep, indicator: str, cycle: str | None) -> dict[str, dict[int | None, float]]:
    out: dict[str, dict[int | None, float]] = {}
    for label, jobs in sweep.settings().items():
        vals: dict[int | None, float] = {}
        for j in jobs:
            v = j.indicator(indicator, cycle)
            if math.isfinite(v):
                vals[j.seed] = v
        out[label] = vals
    return out


def group_sensitivity(sweep: Sweep, fe_cycle: str | None = None, level: float = 0.95,
                      params: Sequence[str] | None = None) -> GroupSensitivity:
    """Eq. 27 for CT, CE and FE of one sweep (one parameter group).

    Args:
        sweep: the group's sweep (failed and unfinished jobs are ignored).
        fe_cycle: evaluation cycle for FE; None takes the sweep's first evaluation cycle.
        level: confidence level of the intervals.
        params: the group's parameter keys; None takes :meth:`Sweep.varied_params`.

    Raises:
        ValueError: when the sweep varies no numeric parameter or has fewer than 2 settings.
    """
    keys = tuple(params) if params is not None else sweep.varied_params()
    if not keys:
        raise ValueError(f"sweep {sweep.name!r} varies no numeric config value (swept: {list(sweep.swept_keys)}); "
                         "L_s needs a parameter group such as experiment=learning_rate.")
    table = sweep.setting_params(keys)
    labels = tuple(table)
    proj = project_1d([table[lab] for lab in labels], keys)
    x_of = dict(zip(labels, proj.x))
    cycle = fe_cycle if fe_cycle is not None else (sweep.eval_cycles[0] if sweep.eval_cycles else None)
    if fe_cycle is not None and sweep.eval_cycles and fe_cycle not in sweep.eval_cycles:
        raise ValueError(f"fe_cycle={fe_cycle!r} is not an evaluation cycle of sweep {sweep.name!r}; "
                         f"choose one of {list(sweep.eval_cycles)}.")
    result = GroupSensitivity(name=sweep.name, projection=proj, settings=labels, fe_cycle=cycle)
    censored_ce = sum(1 for j in sweep.ok_jobs if j.ce is None)
    for ind in INDICATORS:
        per = {lab: v for lab, v in _per_setting(sweep, ind, cycle).items() if lab in x_of}
        means = {lab: float(np.mean(list(v.values()))) for lab, v in per.items() if v}
        if len(means) < 2:
            nan = float("nan")
            result.indicators[ind] = IndicatorSensitivity(ind, None, None, nan, nan, None, None, nan,
                                                          mean_ci([], level), False)
            continue
        best = min(means, key=lambda k: (means[k], labels.index(k)))
        worst = max(means, key=lambda k: (means[k], -labels.index(k)))
        ls = sensitivity_level(means[best], means[worst], x_of[best], x_of[worst])
        seeds = sorted({s for v in per.values() for s in v}, key=lambda s: (s is None, s or 0))
        ls_seed: list[float] = []
        for s in seeds:
            ys = {lab: v[s] for lab, v in per.items() if s in v}
            if len(ys) < 2:
                continue
            b = min(ys, key=lambda k: (ys[k], labels.index(k)))
            w = max(ys, key=lambda k: (ys[k], -labels.index(k)))
            ls_seed.append(sensitivity_level(ys[b], ys[w], x_of[b], x_of[w]))
        diff = welch_diff_ci(list(per[worst].values()), list(per[best].values()), level)
        result.indicators[ind] = IndicatorSensitivity(
            indicator=ind, best=best, worst=worst, y_best=means[best], y_worst=means[worst],
            ci_best=mean_ci(list(per[best].values()), level), ci_worst=mean_ci(list(per[worst].values()), level),
            ls_pct=ls, ls_per_seed=mean_ci(ls_seed, level), settled=diff.excludes_zero and diff.diff > 0,
            censored=censored_ce if ind == "ce" else 0)
    return result


def _fmt(v: float | None, digits: int = 4) -> str:
    if v is not None and v == math.inf:
        return "inf (best and worst share x)"
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


def table6_rows(groups: Sequence[GroupSensitivity]) -> tuple[list[str], list[list[str]]]:
    """Table 6 as rows: group, row kind, then for each indicator ours and the paper's value."""
    cols = ["Group", "Row"]
    for ind in INDICATORS:
        cols += [f"{ind.upper()} ours", f"{ind.upper()} paper"]
    rows: list[list[str]] = []
    for g in groups:
        paper = PAPER_TABLE6.get(g.name, {})
        label = STUDY_GROUPS.get(g.name, g.name)
        for kind in ("worst", "best", "L_s (%)", "L_s per seed (%)", "best/worst setting", "settled"):
            row = [label if kind == "worst" else "", kind]
            for ind in INDICATORS:
                r = g.indicators.get(ind)
                p = paper.get(ind, (None, None, None))
                if r is None:
                    row += ["-", "-"]
                    continue
                if kind == "worst":
                    ours = format_ci(r.ci_worst, 4) if r.ci_worst is not None else "-"
                    row += [ours, _fmt(p[0])]
                elif kind == "best":
                    ours = format_ci(r.ci_best, 4) if r.ci_best is not None else "-"
                    row += [ours, _fmt(p[1])]
                elif kind == "L_s (%)":
                    row += [_fmt(r.ls_pct), _fmt(p[2])]
                elif kind == "L_s per seed (%)":
                    row += [format_ci(r.ls_per_seed, 3) if r.ls_per_seed.n else "-", ""]
                elif kind == "best/worst setting":
                    if r.best is None:
                        row += ["-", ""]
                    else:
                        row += [f"{r.best} / {r.worst}" if r.best != r.worst else "all settings equal", ""]
                else:
                    note = "yes" if r.settled else "no (interval of worst-best includes 0)"
                    if ind == "ce" and r.censored:
                        note += f"; {r.censored} job(s) not converged, counted as their episode count"
                    row += [note if r.best else "-", ""]
            rows.append(row)
    return cols, rows


def table6_markdown(groups: Sequence[GroupSensitivity], level: float = 0.95) -> str:
    """Table 6 (ours beside the paper's) with the projection of each group, as Markdown."""
    cols, rows = table6_rows(groups)
    lines = ["# Table 6: sensitivity levels (eq. 27)", "",
             "Lower is better for every indicator. Ours: mean over seeds with its "
             f"{level:.0%} t interval; FE is the SoC-corrected fuel on the named evaluation cycle. "
             "Projection: log10 of parameters spanning >= 10x, z-scored, PC1 by SVD, scores mapped to [1, 2] "
             "(docs/reproduction.md, 'Sensitivity level').", ""]
    lines.append(markdown_table(cols, rows))
    lines += ["", "## Projections", ""]
    prow = []
    for g in groups:
        p = g.projection
        prow.append([STUDY_GROUPS.get(g.name, g.name),
                     ", ".join(f"{k} ({t})" for k, t in zip(p.keys, p.transforms)),
                     ", ".join(f"{k}: {v:+.3f}" for k, v in zip(p.kept, p.direction)),
                     f"{p.explained:.3f}" if math.isfinite(p.explained) else "-",
                     "; ".join(f"{s}: {x:.3f}" for s, x in zip(g.settings, p.x)),
                     g.fe_cycle or "-"])
    lines.append(markdown_table(["Group", "parameters (transform)", "PC1 loadings", "explained", "x per setting",
                                 "FE cycle"], prow))
    return "\n".join(lines)


def paper_implied_ratio(group: str, indicator: str) -> float:
    """``||x_best|| / ||x_best - x_worst||`` implied by the paper's Table 6 (``L_s / (|dy| / y_best)``).

    Example:
        >>> round(paper_implied_ratio("learning_rate", "fe"), 3)
        1.571
    """
    worst, best, ls = PAPER_TABLE6[group][indicator]
    if worst is None or best is None or ls is None:
        return float("nan")
    return ls / (abs(worst - best) / best * 100.0)

