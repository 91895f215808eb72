"""Policy selection: the validation cases, the ranking rule and the kept (best-validated) policy.

The trainer validates its deterministic policy before training, every ``trainer.eval_every`` episodes
(and ``trainer.eval_every_frames`` frames) and at the end, on the training distribution
(``trainer.validation_cycles`` x ``trainer.validation_socs``), never on the test cycles. Each policy is
driven at every target of ``trainer.validation_ref_shifts`` and scored at its best one;
:class:`Selection` keeps the best policy so far with that target (:data:`SELECTION_RULE`,
:func:`selection_key`).

Example:
    >>> selection_key({"udds@0.28": {"soc_error_pct": 7.0, "fuel_corrected_l_per_100km": 4.0}})
    (1, 7.0, 4.0)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl.sim import simulate
from phev_marl.train.logging import validation_scalars
from phev_marl.train.policy import summary_of

__all__ = ["SELECTION_RULE", "SOC_ERROR_LIMIT_PCT", "Selection", "Validation", "selection_key"]

SOC_ERROR_LIMIT_PCT = 5.0
"""The charge-sustaining threshold of the paper (and of most test regulations), %."""

SELECTION_RULE = (
    "the kept policy is the best-validated one: validated before training and every trainer.eval_every "
    "episodes on trainer.validation_cycles x trainer.validation_socs (the training distribution, never "
    "the test cycles trainer.eval_cycles), each policy at its best target of trainer.validation_ref_shifts "
    "(kept with it); charge-sustaining in every case (SoC error <= "
    "trainer.selection_soc_error_pct) beats not; then the lower mean SoC-corrected fuel; else the smaller worst "
    "SoC error (trainer.selection_key)"
)


def selection_key(cases: dict[str, dict[str, float]], limit_pct: float = SOC_ERROR_LIMIT_PCT) -> tuple[int, float, float]:
    """How the trainer ranks policies on the validation cases (smaller is better).

    A policy that is charge-sustaining in every case (SoC error of eq. 28 at most ``limit_pct``,
    ``trainer.selection_soc_error_pct``; :data:`SOC_ERROR_LIMIT_PCT` by default) beats one that is
    not; among charge-sustaining policies the lower mean SoC-corrected fuel wins; among the others the smaller worst SoC error. Returns ``(0,
    worst SoC error or 0, mean corrected fuel)`` for a sustaining policy, ``(1, worst SoC error,
    mean corrected fuel)`` otherwise (the last entry is logged either way). The fuel includes the
    engine starts' fuel (``fuel_total_corrected_l_per_100km``) where the summary has it.

    Example:
        >>> selection_key({"a": {"soc_error_pct": 1.0, "fuel_corrected_l_per_100km": 5.0}})
        (0, 0.0, 5.0)
    """
    worst = max(m["soc_error_pct"] for m in cases.values())
    key = "fuel_total_corrected_l_per_100km"  # with the engine starts' fuel, when the summary has it
    fuel = float(np.mean([m.get(key, m["fuel_corrected_l_per_100km"]) for m in cases.values()]))
    if worst <= limit_pct:
        return (0, 0.0, fuel)
    return (1, float(worst), fuel)


@dataclass(frozen=True)
class Validation:
    """One validated policy: its cases (``"<cycle>@<soc>"`` -> summary) at its best target, their
    :func:`selection_key` and that target (a shift off each case's initial SoC)."""

    cases: dict[str, dict[str, float]]
    key: tuple[int, float, float]
    ref_shift: float

    def scalars(self, n_shifts: int, per_case: bool = False) -> dict[str, float]:
        """The TensorBoard scalars of this validation (``val/...``: the means over the cases, each case's
        own with ``per_case``; the target only if several were tried)."""
        out = validation_scalars(self.cases, per_case)
        out["val/fuel_corrected_l_per_100km"] = self.key[2]
        out["val/soc_error_max_pct"] = max(m["soc_error_pct"] for m in self.cases.values())
        if n_shifts > 1:
            out["val/ref_shift"] = self.ref_shift
        return out


class Selection:
    """The validation cases of a run and the policy kept so far.

    Args:
        trainer_cfg: the config's ``trainer`` node (``validation_cycles``, ``validation_socs``,
            ``validation_ref_shifts``, ``selection_soc_error_pct``).

    Attributes:
        best: the kept policy (``episode``, ``score``, ``actor`` weights, ``cases``, ``ref_shift``), or None.
        history: every validation (``episode``, ``frames``, ``score``, ``ref_shift`` and the cases).
    """

    def __init__(self, trainer_cfg: Any) -> None:
        self.cycles = [str(name) for name in trainer_cfg.validation_cycles]
        self.shifts = np.array([float(x) for x in trainer_cfg.validation_ref_shifts])  # the targets tried
        self.socs = np.array([float(x) for x in trainer_cfg.validation_socs])
        self.limit_pct = float(trainer_cfg.selection_soc_error_pct)
        # The validation cycles in batches of equal time axes: one simulate call drives a batch's cycles x
        # SoCs x shifts (12 phase orders x 3 x 4 = 144 vehicles in 0.3-0.5 s, instead of 12 calls of 12).
        groups: dict[bytes, list[Any]] = {}
        for name in self.cycles:
            cyc = _cycles.load(name)
            groups.setdefault(cyc.time_s.tobytes(), []).append((name, cyc))
        self._batches = list(groups.values())
        self.best: dict[str, Any] | None = None
        self.history: list[dict[str, Any]] = []

    def run(self, controller: Callable[[Any, np.ndarray], Any], policy: Any, simulator: Any) -> Validation:
        """Drive every case at every target with ``controller(policy, shifts)`` (one controller of a
        vehicle per case and target) and score the policy at its best target (the first of equal keys).

        One ``simulate`` call drives all cycles of a length at once: the vehicles are the cycles x the
        SoCs x the shifts (each drives as it would alone)."""
        shifts, socs = self.shifts, self.socs
        per_case = socs.size * shifts.size  # vehicle i of a cycle: SoC i // n_shifts, shift i % n_shifts
        soc0 = np.repeat(socs, shifts.size)
        results: dict[str, list[dict[str, Any]]] = {}
        for batch in self._batches:
            ctrl = controller(policy, np.tile(shifts, socs.size * len(batch)))
            res = simulate(ctrl, [cyc for _, cyc in batch for _ in range(per_case)], np.tile(soc0, len(batch)),
                           simulator=simulator, record="summary")
            for b, (name, _) in enumerate(batch):
                results[name] = res.summary[b * per_case:(b + 1) * per_case]
        per_shift: list[dict[str, dict[str, float]]] = [{} for _ in shifts]
        for name in self.cycles:  # in the configured order
            for i, summ in enumerate(results[name]):
                per_shift[i % shifts.size][f"{name}@{soc0[i]:g}"] = summary_of(summ)
        keys = [selection_key(c, self.limit_pct) for c in per_shift]
        j = min(range(shifts.size), key=keys.__getitem__)
        return Validation(cases=per_shift[j], key=keys[j], ref_shift=float(shifts[j]))

    def record(self, step: int, frames: int, result: Validation, actor: Callable[[], dict[str, Any]]) -> bool:
        """Add ``result`` (of the policy at episode ``step``, ``frames`` collected) to the history and keep
        the policy if it beats the kept one; ``actor()`` gives its weights (called only then). Returns
        whether it was kept."""
        self.history.append({"episode": step, "frames": frames, "score": list(result.key), "ref_shift": result.ref_shift,
                             **result.cases})
        if self.best is not None and not result.key < tuple(self.best["score"]):
            return False
        self.best = {"episode": step, "score": list(result.key), "actor": actor(), "cases": result.cases,
                     "ref_shift": result.ref_shift}
        return True

    def state(self) -> dict[str, Any]:
        """The selection so far (``history`` and ``best``), as a checkpoint holds it: restored with
        :meth:`load_state`, the run validates and keeps policies as it would have without a stop."""
        return {"history": list(self.history), "best": self.best}

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state` (the history and the kept policy with its weights and target)."""
        self.history = list(state["history"])
        self.best = state.get("best")
