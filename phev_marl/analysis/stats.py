"""Means with Student-t confidence intervals over seeds, and verdicts that only claim what they can.

The paper reports one run per setting. Here every setting is run with several seeds and each
indicator is summarised as a mean with a two-sided 95 % Student-t interval,
``mean +- t_{0.975, n-1} * s / sqrt(n)`` (``s`` the sample standard deviation, ``ddof=1``).
A claim such as "R_rel = 0.2 is best" is made by :func:`verdict_best` only when the interval of
the difference between the leader and *every* other setting (Welch, Bonferroni-corrected over the
comparisons) excludes zero in the leader's favour; otherwise the verdict says that the data do not
settle it and names the setting that could not be separated.

Only numpy and :mod:`math` are used (the Student-t quantile comes from the regularised incomplete
beta function, so scipy is not needed).

Example:
    >>> ci = mean_ci([1.0, 2.0, 3.0])
    >>> round(ci.mean, 3), round(ci.low, 3), round(ci.high, 3)
    (2.0, -0.484, 4.484)
    >>> verdict_best({"a": [10.0, 10.1, 9.9], "b": [1.0, 1.1, 0.9]}, higher_is_better=True).settled
    True
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from phev_marl._validate import number

__all__ = [
    "MeanCI",
    "DiffCI",
    "Verdict",
    "t_cdf",
    "t_quantile",
    "mean_ci",
    "welch_diff_ci",
    "verdict_best",
    "verdict_compare",
    "format_ci",
]


# -- Student t ------------------------------------------------------------------------------------


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta function ``I_x(a, b)``."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(log_front)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """Cumulative distribution function of Student's t with ``df`` degrees of freedom.

    Example:
        >>> round(t_cdf(0.0, 3), 6)
        0.5
    """
    if not df > 0:
        raise ValueError(f"t_cdf: degrees of freedom must be > 0, got {df!r}; use n - 1 for n >= 2 samples.")
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """Quantile of Student's t (the inverse of :func:`t_cdf`), by bisection to 1e-12.

    Args:
        p: probability in (0, 1), e.g. 0.975 for a two-sided 95 % interval.
        df: degrees of freedom (> 0), ``n - 1`` for a mean of ``n`` samples.

    Example:
        >>> round(t_quantile(0.975, 2), 4)
        4.3027
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"t_quantile: p must be in (0, 1), got {p!r}; e.g. 0.975 for a 95 % interval.")
    if not df > 0:
        raise ValueError(f"t_quantile: degrees of freedom must be > 0, got {df!r}; use n - 1 for n >= 2 samples.")
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


# -- intervals ------------------------------------------------------------------------------------


def _clean(values: Sequence[float] | np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).ravel()
    return arr[np.isfinite(arr)]


def _check_level(level: float) -> None:
    number("confidence level", level, low=0, high=1, low_open=True, high_open=True, hint="e.g. level=0.95")


@dataclass(frozen=True)
class MeanCI:
    """A mean with its two-sided Student-t interval.

    Attributes:
        mean: sample mean (NaN when no finite value was given).
        low: lower bound of the interval (NaN with fewer than 2 values).
        high: upper bound of the interval (NaN with fewer than 2 values).
        std: sample standard deviation, ``ddof=1`` (NaN with fewer than 2 values).
        n: number of finite values used (NaN and inf are dropped).
        level: confidence level, e.g. 0.95.
    """

    mean: float
    low: float
    high: float
    std: float
    n: int
    level: float

    @property
    def half_width(self) -> float:
        """Half the interval width (NaN with fewer than 2 values)."""
        return 0.5 * (self.high - self.low)


def mean_ci(values: Sequence[float] | np.ndarray, level: float = 0.95) -> MeanCI:
    """Mean and two-sided Student-t interval of the finite entries of ``values``.

    Args:
        values: one number per seed (NaN entries, e.g. failed jobs, are dropped).
        level: confidence level in (0, 1).

    Returns:
        A :class:`MeanCI`; with one value the interval is NaN (one seed settles nothing).

    Example:
        >>> mean_ci([4.0]).n, math.isnan(mean_ci([4.0]).low)
        (1, True)
    """
    _check_level(level)
    arr = _clean(values, "values")
    n = int(arr.size)
    if n == 0:
        nan = float("nan")
        return MeanCI(nan, nan, nan, nan, 0, level)
    mean = float(arr.mean())
    if n < 2:
        nan = float("nan")
        return MeanCI(mean, nan, nan, nan, 1, level)
    std = float(arr.std(ddof=1))
    half = t_quantile(0.5 + level / 2.0, n - 1) * std / math.sqrt(n)
    return MeanCI(mean, mean - half, mean + half, std, n, level)


@dataclass(frozen=True)
class DiffCI:
    """The difference of two means ``mean(a) - mean(b)`` with its Welch interval.

    Attributes:
        diff: ``mean(a) - mean(b)``.
        low: lower bound (NaN when either side has fewer than 2 values).
        high: upper bound (NaN when either side has fewer than 2 values).
        df: Welch-Satterthwaite degrees of freedom.
        level: confidence level of the interval.
    """

    diff: float
    low: float
    high: float
    df: float
    level: float

    @property
    def excludes_zero(self) -> bool:
        """True when the interval lies entirely on one side of zero."""
        return bool(np.isfinite(self.low) and np.isfinite(self.high) and (self.low > 0 or self.high < 0))


def welch_diff_ci(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                  level: float = 0.95) -> DiffCI:
    """Welch interval of ``mean(a) - mean(b)`` (unequal variances).

    Example:
        >>> welch_diff_ci([3.0, 3.1, 2.9], [1.0, 1.1, 0.9]).excludes_zero
        True
    """
    _check_level(level)
    x, y = _clean(a, "a"), _clean(b, "b")
    nan = float("nan")
    if x.size == 0 or y.size == 0:
        return DiffCI(nan, nan, nan, nan, level)
    diff = float(x.mean() - y.mean())
    if x.size < 2 or y.size < 2:
        return DiffCI(diff, nan, nan, nan, level)
    vx, vy = float(x.var(ddof=1)) / x.size, float(y.var(ddof=1)) / y.size
    se2 = vx + vy
    if se2 == 0.0:
        return DiffCI(diff, diff, diff, float("inf"), level)
    df = se2 ** 2 / (vx ** 2 / (x.size - 1) + vy ** 2 / (y.size - 1)) if (vx > 0 or vy > 0) else float("inf")
    half = t_quantile(0.5 + level / 2.0, df) * math.sqrt(se2)
    return DiffCI(diff, diff - half, diff + half, float(df), level)


def format_ci(ci: MeanCI, digits: int = 3) -> str:
    """``"mean [low, high]"`` (or just the mean for one value, ``"-"`` for none).

    Example:
        >>> format_ci(mean_ci([1.0, 2.0, 3.0]), 2)
        '2.00 [-0.48, 4.48]'
    """
    if ci.n == 0:
        return "-"
    if ci.n < 2:
        return f"{ci.mean:.{digits}f} (n=1)"
    return f"{ci.mean:.{digits}f} [{ci.low:.{digits}f}, {ci.high:.{digits}f}]"


# -- verdicts -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Verdict:
    """What the data say about a claim.

    Attributes:
        claim: the claim examined, e.g. ``"R_rel=0.2 is best"``.
        leader: the setting with the best mean (``None`` when no setting has data).
        settled: True only when every interval needed for the claim excludes zero.
        text: one sentence for the report, either the claim with its interval or
            "the data do not settle it" with the reason.
    """

    claim: str
    leader: str | None
    settled: bool
    text: str


def verdict_best(groups: Mapping[str, Sequence[float] | np.ndarray], *, higher_is_better: bool,
                 what: str = "the indicator", level: float = 0.95) -> Verdict:
    """Which setting is best, claimed only when the intervals support it.

    The leader is the setting with the best mean. It is declared best when, for every other
    setting, the Welch interval of the difference (at level ``1 - (1 - level) / (k - 1)``,
    Bonferroni over the ``k - 1`` comparisons) lies entirely on the leader's side of zero.

    Args:
        groups: setting label -> one value per seed.
        higher_is_better: True for rewards, False for fuel, time or episodes.
        what: name of the indicator for the sentence.
        level: family-wise confidence level.

    Raises:
        ValueError: when ``groups`` is empty.

    Example:
        >>> v = verdict_best({"0.0": [1.0, 1.2, 0.8], "0.2": [1.1, 0.9, 1.3]}, higher_is_better=True)
        >>> v.settled, v.leader
        (False, '0.2')
    """
    _check_level(level)
    if not groups:
        raise ValueError("verdict_best: groups is empty; pass {setting label: [value per seed, ...]}.")
    means = {k: float(np.mean(_clean(v, k))) if _clean(v, k).size else float("nan") for k, v in groups.items()}
    finite = {k: m for k, m in means.items() if np.isfinite(m)}
    sense = "highest" if higher_is_better else "lowest"
    if not finite:
        return Verdict(f"best {what}", None, False, f"No setting has data for {what}; the data do not settle it.")
    leader = (max if higher_is_better else min)(finite, key=lambda k: finite[k])
    claim = f"{leader} is best on {what}"
    others = [k for k in groups if k != leader and k in finite]
    no_data = [k for k in groups if k not in finite]
    skipped = f" (no data for {', '.join(no_data)})" if no_data else ""
    if not others:
        return Verdict(claim, leader, False,
                       f"Only one setting ({leader}) has data{skipped}; the data do not settle it.")
    n_lead = _clean(groups[leader], leader).size
    if n_lead < 2:
        return Verdict(claim, leader, False,
                       f"{leader} has the {sense} mean {what} but only {n_lead} seed(s); the data do not settle it "
                       f"(run at least 3 seeds){skipped}.")
    level_each = 1.0 - (1.0 - level) / len(others)
    unsettled: list[str] = []
    worst_margin: DiffCI | None = None
    for other in others:
        d = welch_diff_ci(groups[leader], groups[other], level_each)
        favourable = (d.low > 0) if higher_is_better else (d.high < 0)
        if not (d.excludes_zero and favourable):
            unsettled.append(f"{other} (difference {d.diff:+.4g}, interval [{d.low:.4g}, {d.high:.4g}])")
        elif worst_margin is None or abs(d.diff) < abs(worst_margin.diff):
            worst_margin = d
    lead_ci = mean_ci(groups[leader], level)
    pooled = np.concatenate([_clean(groups[k], k) for k in [leader, *others]])
    if pooled.size and float(pooled.max() - pooled.min()) == 0.0:
        return Verdict(claim, None, False,
                       f"Every setting gives the same {what} ({float(pooled[0]):.4g}) on every seed; nothing to rank, "
                       f"the data do not settle it{skipped}.")
    if unsettled:
        return Verdict(claim, leader, False,
                       f"{leader} has the {sense} mean {what} ({format_ci(lead_ci, 4)}), but the data do not settle "
                       f"which setting is best: at {level:.0%} (Bonferroni over {len(others)} comparisons) it cannot "
                       f"be separated from " + "; ".join(unsettled) + f"{skipped}.")
    return Verdict(claim, leader, True,
                   f"{leader} is best on {what} ({format_ci(lead_ci, 4)}): every difference to the other settings "
                   f"excludes zero at {level:.0%} (Bonferroni over {len(others)} comparisons){skipped}.")


def verdict_compare(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, *, name_a: str,
                    name_b: str, higher_is_better: bool, what: str, level: float = 0.95) -> Verdict:
    """Whether ``name_a`` beats ``name_b`` on ``what``, claimed only when the interval supports it.

    Example:
        >>> verdict_compare([4.4, 4.41, 4.39], [4.5, 4.52, 4.51], name_a="multi-agent", name_b="single-agent",
        ...                 higher_is_better=False, what="fuel").settled
        True
    """
    d = welch_diff_ci(a, b, level)
    claim = f"{name_a} beats {name_b} on {what}"
    if not np.isfinite(d.low):
        return Verdict(claim, None, False, f"{claim}? The data do not settle it (fewer than 2 seeds on a side).")
    favourable = (d.low > 0) if higher_is_better else (d.high < 0)
    unfavourable = (d.high < 0) if higher_is_better else (d.low > 0)
    interval = f"difference {d.diff:+.4g}, {level:.0%} interval [{d.low:.4g}, {d.high:.4g}]"
    if favourable:
        return Verdict(claim, name_a, True, f"{name_a} beats {name_b} on {what} ({interval}).")
    if unfavourable:
        return Verdict(claim, name_b, True, f"{name_b} beats {name_a} on {what} ({interval}); the claim is refuted.")
    return Verdict(claim, None, False, f"The data do not settle whether {name_a} beats {name_b} on {what} ({interval}).")
