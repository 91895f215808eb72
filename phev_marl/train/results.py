"""What a training run reports: :class:`TrainResult` and its tables, the HParams metrics and the
convergence episode.

Example:
    >>> convergence_episode([-10, -8, -5, -4, -4, -4, -4], window=2, band=0.05)
    5
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phev_marl.envs.options import EnvOptions
from phev_marl.sim.core import Simulator
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.baselines import Rows, baseline_rows, same_soc_gaps
from phev_marl.train.convergence import convergence_episode as _convergence_episode
from phev_marl.train.episodes import EpisodeRecord
from phev_marl.train.logging import summary_table
from phev_marl.train.policy import SUMMARY_KEYS
from phev_marl.train.selection import SOC_ERROR_LIMIT_PCT

__all__ = ["CONVERGENCE_CRITERION", "HPARAM_METRICS", "TrainResult", "convergence_episode", "hparam_metrics"]

CONVERGENCE_CRITERION = (
    "first episode e such that the moving average (window trainer.convergence_window, ending at each "
    "episode) of the total episode reward stays, from e to the last episode, within "
    "trainer.convergence_band * |final moving average| of the final moving average; null if it stayed "
    "there for fewer than window episodes (not converged); phev_marl.train.convergence"
)

HPARAM_METRICS: tuple[str, ...] = ("gap_to_dp_same_soc_pct", "fuel_total_corrected_l_per_100km", "soc_error_pct")
"""The final evaluation metrics per test cycle that TensorBoard's HParams dashboard shows (tags
``final/<cycle>/<metric>``; the gap only with ``trainer.compare_baselines=true``, it needs a DP solve),
beside ``final/convergence_episode``."""

_LABELS = {"multi": "multi-agent", "single": "single-agent", "joint": "joint"}


def hparam_metrics(cfg: Any) -> list[str]:
    """The HParams metric tags of a run: :data:`HPARAM_METRICS` per test cycle and the convergence episode."""
    names = [m for m in HPARAM_METRICS if m != "gap_to_dp_same_soc_pct" or cfg.trainer.compare_baselines]
    return [f"final/{c}/{m}" for c in cfg.trainer.eval_cycles for m in names] + ["final/convergence_episode"]


def convergence_episode(rewards: list[float], window: int, band: float) -> int | None:
    """The convergence episode of a learning curve, or None (one definition for the project:
    :func:`phev_marl.train.convergence.convergence_episode`, see :data:`CONVERGENCE_CRITERION`).

    Example:
        >>> convergence_episode([-10, -8, -5, -4, -4, -4, -4], window=2, band=0.05)
        5
    """
    return _convergence_episode(rewards, window=window, band=band).episode


@dataclass
class TrainResult:
    """The outcome of :meth:`phev_marl.train.trainer.Trainer.train`."""

    run_dir: Path
    episodes: int
    frames: int
    computation_time_s: float
    convergence_episode: int | None
    eval: dict[str, dict[str, float]]
    eval_start: dict[str, dict[str, float]]
    eval_last: dict[str, dict[str, float]] = field(default_factory=dict)
    best_episode: int | None = None
    history: list[EpisodeRecord] = field(default_factory=list)
    system: str = "multi"
    eval_initial_soc: float = EnvOptions().initial_soc
    vehicle_name: str = "immd_phev"
    gap_to_dp_same_soc_pct: dict[str, float] = field(default_factory=dict)

    def table(self) -> str:
        """The learned system's evaluation, before and after training."""
        label = _LABELS.get(self.system, self.system)
        rows = {f"{label} (start)": self.eval_start}
        if self.eval_last and self.eval_last is not self.eval:
            rows[f"{label} (last)"] = self.eval_last
        rows[label] = self.eval
        return (f"Trained {self.episodes} episodes ({self.frames} frames) in {self.computation_time_s:.0f} s; "
                f"convergence episode: {self.convergence_episode}; kept the policy of episode {self.best_episode} "
                f"(best on the validation cases, not on these test cycles)\n" + summary_table(rows))

    def baseline_table(self, precomputed: tuple[Rows, dict[str, float]] | None = None) -> str:
        """The learned system beside the rule-based and DP baselines (``phev_marl.control``); their rows are
        computed here unless ``precomputed`` (:func:`~phev_marl.train.baselines.baseline_rows`) gives them."""
        label = _LABELS.get(self.system, self.system)
        rows: dict[str, dict[str, dict[str, float]]] = {}
        baselines, gaps = _baselines(list(self.eval), self.eval_initial_soc, self.vehicle_name, self.eval, label,
                                      self.gap_to_dp_same_soc_pct, precomputed)
        rows.update(baselines)
        rows[label] = self.eval
        text = ("Same-SoC gap to DP (raw fuel with starts against the DP optimum from the same initial SoC to the "
                "same end SoC; no price for SoC, docs/metrics.md):\n"
                + "\n".join(f"  {m:<20} " + "  ".join(f"{c} {g:+.1f} %" for c, g in per.items()) for m, per in gaps.items())
                + "\nComparison (fuel with engine starts, and SoC-corrected; docs/metrics.md):\n" + summary_table(rows))
        over = [c for c, m in self.eval.items() if m["soc_error_pct"] > SOC_ERROR_LIMIT_PCT]
        if over:
            text += (f"\nnote: the {label} SoC error exceeds {SOC_ERROR_LIMIT_PCT:g} % on {', '.join(over)}: it is not "
                     "charge-sustaining there, and the corrected fuel prices its SoC change at the best "
                     "fuel-to-battery efficiency.")
        return text


def _baselines(cycles: list[str], soc0: float, vehicle_name: str, learned: dict[str, dict[str, float]],
               label: str, learned_gaps: dict[str, float] | None = None,
               precomputed: tuple[Rows, dict[str, float]] | None = None) -> tuple[Rows, dict[str, dict[str, float]]]:
    """Rule-based and DP on the test cycles, and the same-SoC gap to DP of rule-based and the learned
    policy (per cycle, %; ``learned_gaps``: the learned policy's, if the trainer already has them;
    ``precomputed``: :func:`~phev_marl.train.baselines.baseline_rows`'s result, e.g. from a
    :class:`~phev_marl.train.baselines.BaselineWorker`)."""
    out, rule_gaps = precomputed or baseline_rows(cycles, soc0, vehicle_name, SUMMARY_KEYS)
    gaps = {"rule-based": rule_gaps}
    gaps[label] = dict(learned_gaps) if learned_gaps else same_soc_gaps(
        learned, soc0, Simulator(load_vehicle(vehicle_name)))
    return out, gaps
