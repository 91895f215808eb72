"""The convergence episode (CE), computed from a logged learning curve.

Definition (also in ``docs/reproduction.md``, section "Convergence episode"):

1. ``m_k`` is the trailing moving average of the episode reward over the ``window`` episodes
   ``k - window + 1 .. k`` (1-based episode numbers); it exists for ``k >= window``.
2. The final value is ``m_N``, the moving average of the last ``window`` episodes.
3. The band is ``band * max(|m_N|, floor)`` around ``m_N`` (``band`` relative, default 0.05;
   ``floor`` keeps the band from vanishing when the final reward is close to zero); optionally
   (``noise_se > 0``, off by default) at least that many standard errors of the last window's mean.
4. CE is the first episode ``k >= window`` such that ``|m_j - m_N| <= band_abs`` for every
   ``j >= k``: from CE on, the smoothed curve never leaves the band again.
5. A curve counts as converged only when it stayed in the band for at least ``window`` episodes
   (``CE <= N - window + 1``); otherwise, or when ``N < window``, CE is ``None`` ("not converged
   within N episodes"). Without this rule every curve would "converge" at its last episode.

The defaults (``window=5``, ``band=0.05``) are the trainer's ``trainer.convergence_window`` and
``trainer.convergence_band``; :mod:`phev_marl.analysis.sweep` reads them from each job's config
so that this module and the trainer's ``metrics.json`` agree.

Example:
    >>> curve = [-100, -80, -60, -40, -20, -10, -10, -10, -10, -10, -10, -10, -10, -10]
    >>> convergence_episode(curve, window=3, band=0.05).episode
    8
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Convergence", "moving_average", "convergence_episode", "DEFAULT_WINDOW", "DEFAULT_BAND"]

DEFAULT_WINDOW: int = 5
"""Moving-average window, episodes (the trainer's ``trainer.convergence_window``)."""

DEFAULT_BAND: float = 0.05
"""Relative band around the final moving average (the trainer's ``trainer.convergence_band``)."""

DEFAULT_NOISE_SE: float = 0.0
"""If > 0, the band is at least this many standard errors of the last window's mean reward (off by
default: with a short window the SE also absorbs a trend, so a still-rising curve would count as
converged)."""


def _as_curve(rewards: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.asarray(rewards, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"the learning curve must be 1-D (one reward per episode), got shape {arr.shape}; "
                         "pass one agent's curve or the sum over agents.")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0]) + 1
        raise ValueError(f"the learning curve has a non-finite reward at episode {bad}; "
                         "drop or fix the episode before computing convergence.")
    return arr


def moving_average(rewards: Sequence[float] | np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over full windows: element ``i`` averages episodes ``i+1 .. i+window``.

    Args:
        rewards: one reward per episode.
        window: window length in episodes (>= 1).

    Returns:
        An array of length ``max(N - window + 1, 0)``; its element ``i`` belongs to episode ``i + window``.

    Example:
        >>> moving_average([1.0, 2.0, 3.0, 4.0], 2)
        array([1.5, 2.5, 3.5])
    """
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be an integer >= 1 (episodes), got {window!r}; e.g. window=5.")
    arr = _as_curve(rewards)
    if arr.size < window:
        return np.empty(0)
    c = np.concatenate(([0.0], np.cumsum(arr)))
    return (c[window:] - c[:-window]) / window


@dataclass(frozen=True)
class Convergence:
    """The convergence of one learning curve.

    Attributes:
        episode: the convergence episode (1-based), or ``None`` when not converged.
        final_value: ``m_N``, the moving average of the last ``window`` episodes (NaN if ``N < window``).
        band_abs: the absolute half-width of the band around ``final_value``.
        n_episodes: length of the curve.
        window: moving-average window used.
        band: relative band used.
    """

    episode: int | None
    final_value: float
    band_abs: float
    n_episodes: int
    window: int
    band: float

    @property
    def converged(self) -> bool:
        """True when the curve converged within its episodes."""
        return self.episode is not None


def convergence_episode(rewards: Sequence[float] | np.ndarray, window: int = DEFAULT_WINDOW,
                        band: float = DEFAULT_BAND, floor: float = 1e-9,
                        noise_se: float = DEFAULT_NOISE_SE) -> Convergence:
    """The first episode after which the moving average stays within ``band`` of its final value.

    Args:
        rewards: one episode reward per episode, in order (episode 1 first).
        window: moving-average window, episodes.
        band: relative half-width of the band, a fraction of ``|final value|`` (> 0).
        floor: smallest ``|final value|`` used for the band, so a final reward near 0 keeps a band.
        noise_se: the band is at least this many standard errors of the mean of the last ``window``
            rewards: a fixed policy's episode reward still varies with the learning cycle's random
            phase order, and the band must not be narrower than that noise (0 disables it).

    Returns:
        A :class:`Convergence`; ``episode`` is ``None`` when the curve is shorter than ``window`` or
        did not stay in the band for at least ``window`` episodes.

    Raises:
        ValueError: for a non-1-D or non-finite curve, ``window < 1`` or ``band <= 0``.

    Example:
        >>> convergence_episode([-5.0, -5.0, -5.0, -5.0], window=2).episode
        2
        >>> convergence_episode([-1.0, -2.0, -4.0, -8.0], window=2).episode is None
        True
    """
    if not (isinstance(band, (int, float)) and np.isfinite(band) and band > 0):
        raise ValueError(f"band must be a finite fraction > 0, got {band!r}; e.g. band=0.05 for 5 %.")
    ma = moving_average(rewards, window)
    n = int(np.asarray(rewards).size)
    if ma.size == 0:
        return Convergence(None, float("nan"), float("nan"), n, int(window), float(band))
    final = float(ma[-1])
    band_abs = float(band) * max(abs(final), float(floor))
    if noise_se > 0 and window > 1:
        last = np.asarray(rewards, dtype=float)[-int(window):]
        band_abs = max(band_abs, float(noise_se) * float(np.std(last, ddof=1)) / float(np.sqrt(window)))
    outside = np.abs(ma - final) > band_abs * (1.0 + 1e-12)
    if outside.any():
        first_in = int(np.flatnonzero(outside)[-1]) + 1  # index into ma of the first of the final in-band run
    else:
        first_in = 0
    episode = first_in + int(window)  # ma[i] belongs to episode i + window
    if episode > n - int(window) + 1:
        return Convergence(None, final, band_abs, n, int(window), float(band))
    return Convergence(episode, final, band_abs, n, int(window), float(band))
