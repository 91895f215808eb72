"""The driving rules between the agents' actions and the simulator's commands: one stateful, batched home.

:class:`DrivingRules` maps the agents' actions (in [-1, 1]) to the simulator's commands for N vehicles,
with the per-vehicle state the rules need: the MG1 load mapping with its start hysteresis and minimum
load (:func:`sim_commands`), the engine's minimum run time (:func:`engine_hold`) and the charge ceiling
(:func:`charge_guard`). The env core (:class:`phev_marl.envs.core.BatchedCore`) and every learned
controller (:class:`phev_marl.control.learned.LearnedController`, the torch policy and the exported
files) drive through it, so a policy drives in ``simulate`` exactly as it drove in the env.

This module imports numpy only.

Example:
    >>> import numpy as np
    >>> rules = DrivingRules(2, mg1_start_threshold=0.1, mg1_min_load=0.35, mg1_min_on_s=30)
    >>> u1, u2 = rules.commands(np.array([-0.85, 1.0]), np.array([1.0, 1.0]))  # g = 0.075: below the threshold
    >>> u1.tolist()
    [0.0, 1.0]
    >>> rules.track(np.array([False, True])).tolist(), rules.engine_on.tolist()  # the second engine started
    ([False, True], [False, True])
"""

from __future__ import annotations

from typing import Any

import numpy as np

from phev_marl._validate import number as finite_number

__all__ = ["CHARGE_CEILING_BAND", "MG1_ON_THRESHOLD", "DrivingRules", "charge_guard", "check_charge_ceiling",
           "check_mg1_start_threshold", "engine_hold", "sim_commands", "track_engine"]

MG1_ON_THRESHOLD: float = 0.02
"""Smallest MG1 load fraction that turns the engine on in series mode; below it MG1 is idle."""

CHARGE_CEILING_BAND: float = 0.003
"""Hysteresis of the charge ceiling, 1 of SoC: a vehicle stopped at the ceiling may charge again
once its seen SoC is this far below it (:func:`charge_guard`)."""


def check_charge_ceiling(value: Any) -> float | None:
    """The ``charge_ceiling`` option checked: None (no ceiling) or a SoC margin in (band, 0.1];
    ValueError naming it otherwise."""
    if value is None:
        return None
    return finite_number("charge_ceiling", value, low=CHARGE_CEILING_BAND, low_open=True, high=0.1,
                         hint="SoC above the target, e.g. 0.012; null = no ceiling")


def check_mg1_start_threshold(value: Any) -> float:
    """The ``mg1_start_threshold`` option checked: in [:data:`MG1_ON_THRESHOLD`, 0.5]."""
    return finite_number("mg1_start_threshold", value, low=MG1_ON_THRESHOLD, high=0.5)


def sim_commands(a_mg1: Any, a_mg2: Any, engine_on: Any = None, start_threshold: float = MG1_ON_THRESHOLD,
                 min_load: float = 0.0, hold: Any = None) -> tuple[Any, Any]:
    """The simulator's commands for the agents' actions (both in [-1, 1]; floats or arrays).

    MG1's action is a load fraction ``g = (a_mg1 + 1) / 2`` in [0, 1]: -1 means MG1 idle (engine off
    unless the clutch closes), +1 full load (series: full generation; parallel: full MG1 load on the
    engine). Loads below :data:`MG1_ON_THRESHOLD` are idle, so a saturated actor output is truly EV
    and not an idling engine. The whole range moves the operating point (no dead half-range, which
    would give DDPG no gradient). MG2's action is passed through (eq. 21).

    Two options of the env (``mg1_start_threshold``, ``mg1_min_load``):

    * **hysteresis**: a vehicle whose engine was off in the last step (``engine_on`` False, or None)
      needs ``g >= start_threshold`` to generate; one whose engine ran keeps generating down to
      :data:`MG1_ON_THRESHOLD`. A noisy load near the threshold then does not start and stop the
      engine every second; only ``[MG1_ON_THRESHOLD, start_threshold)`` from a stopped engine is EV.
    * **minimum load**: when MG1 generates, its command is ``min_load + (1 - min_load) * g``, so the
      engine never runs on the optimal line below ``min_load`` of MG1's rated power (where it is
      inefficient: 23 % at 5 % load, 36 % at 20 %, docs/env.md); the command still rises with ``g``
      over the whole generating range. In parallel mode the same command is MG1's load on the engine.
    * **minimum run time** (``mg1_min_on_s``): where ``hold`` is True (an engine that started less
      than ``mg1_min_on_s`` steps ago; :func:`engine_hold`) MG1 keeps generating, at least at
      :data:`MG1_ON_THRESHOLD`, so a start buys that much running, as the rule-based and ECMS
      controllers do.

    Example:
        >>> sim_commands(-1.0, 1.0), sim_commands(1.0, 0.5)
        ((0.0, 1.0), (1.0, 0.5))
        >>> sim_commands(-0.9, 0.0, engine_on=False, start_threshold=0.1)  # g = 0.05: the engine stays off
        (0.0, 0.0)
        >>> u1, _ = sim_commands(-0.9, 0.0, engine_on=True, start_threshold=0.1, min_load=0.2)  # it runs
        >>> round(u1, 12)  # 0.2 + 0.8 g
        0.24
    """
    g = 0.5 * (a_mg1 + 1.0)
    if hold is not None:
        g = np.where(hold, np.maximum(g, MG1_ON_THRESHOLD), g) if isinstance(a_mg1, np.ndarray) else (
            max(g, MG1_ON_THRESHOLD) if hold else g)
    if isinstance(a_mg1, np.ndarray):
        if engine_on is None or start_threshold == MG1_ON_THRESHOLD:
            on = g >= (start_threshold if engine_on is None else MG1_ON_THRESHOLD)
        else:
            on = g >= np.where(engine_on, MG1_ON_THRESHOLD, start_threshold)
        load = g if min_load == 0.0 else min_load + (1.0 - min_load) * g
        return np.where(on, load, 0.0), a_mg2
    thr = MG1_ON_THRESHOLD if engine_on else start_threshold
    if g < thr:
        return 0.0, a_mg2
    return (g if min_load == 0.0 else min_load + (1.0 - min_load) * g), a_mg2


def track_engine(on: np.ndarray, engine_on: np.ndarray, run_s: np.ndarray) -> None:
    """After a step, in place: ``engine_on`` = whether the engine ran (``on``), ``run_s`` = steps it has
    run since its last start, this one included (0 when off)."""
    engine_on[:] = on
    run_s += 1
    run_s *= on


def engine_hold(engine_on: np.ndarray, run_s: np.ndarray, min_on_s: int) -> np.ndarray | None:
    """Which engines must keep running (:func:`sim_commands`' ``hold``): on in the last step and run
    for fewer than ``min_on_s`` steps (``run_s``, counting the step of the start); None if
    ``min_on_s == 0``."""
    if min_on_s <= 0:
        return None
    return engine_on & (run_s < min_on_s)


def charge_guard(u_mg1: np.ndarray, u_mg2: np.ndarray, soc_seen: np.ndarray, ceiling: np.ndarray,
                 blocked: np.ndarray, band: float = CHARGE_CEILING_BAND) -> None:
    """The charge ceiling (env option ``charge_ceiling``), in place on the simulator's commands.

    A vehicle is *blocked* from the step where its seen SoC (the SoC plus what an electric stop from
    its speed would return, :meth:`~phev_marl.sim.Vehicle.braking_soc`) reaches ``ceiling`` (its
    target plus ``charge_ceiling``) until it falls to ``ceiling - band``. While blocked, the
    engine may not charge the battery: MG1's command is 0 (idle: series becomes EV, parallel drives
    on the engine alone, even within a started engine's minimum run time) and MG2's is not below 0
    (no parallel load shifting); braking still regenerates, and the battery limiter may still force
    generation. ``blocked`` (bool, one per vehicle) is the state the caller keeps (False at a reset).

    Example:
        >>> u1, u2, blocked = np.array([0.5, 0.5]), np.array([-0.2, -0.2]), np.zeros(2, dtype=bool)
        >>> charge_guard(u1, u2, np.array([0.30, 0.31]), np.array([0.31, 0.31]), blocked)
        >>> u1.tolist(), u2.tolist(), blocked.tolist()
        ([0.5, 0.0], [-0.2, 0.0], [False, True])
    """
    np.copyto(blocked, np.where(blocked, soc_seen > ceiling - band, soc_seen >= ceiling))
    u_mg1[blocked] = 0.0
    np.maximum(u_mg2, 0.0, out=u_mg2, where=blocked)


class DrivingRules:
    """The rules from actions to commands for N vehicles, with their state (one instance per batch).

    Call :meth:`reset` at each vehicle's episode start, :meth:`commands` before each step and
    :meth:`track` after it with whether each engine ran.

    Args:
        n: vehicles.
        mg1_start_threshold, mg1_min_load, mg1_min_on_s: the env options of those names
            (:func:`sim_commands`, :func:`engine_hold`).
        charge_ceiling: the SoC margin above each vehicle's target at which the engine stops charging
            (:func:`charge_guard`); None = no ceiling. Checked by :func:`check_charge_ceiling`.

    State (arrays of shape (N,)): ``engine_on`` (the engine ran in the last step), ``run_s`` (steps it
    has run since its start; 0 when off), ``blocked`` (at the charge ceiling).
    """

    def __init__(self, n: int, mg1_start_threshold: float = MG1_ON_THRESHOLD, mg1_min_load: float = 0.0,
                 mg1_min_on_s: int = 0, charge_ceiling: float | None = None) -> None:
        self.n = int(n)
        self.mg1_start_threshold = float(mg1_start_threshold)
        self.mg1_min_load = float(mg1_min_load)
        self.mg1_min_on_s = int(mg1_min_on_s)
        self.charge_ceiling = check_charge_ceiling(charge_ceiling)
        self.engine_on = np.zeros(n, dtype=bool)
        self.run_s = np.zeros(n, dtype=np.int64)
        self.blocked = np.zeros(n, dtype=bool)
        self._u2 = np.zeros(n)
        self._ceiling = np.zeros(n)

    @classmethod
    def from_options(cls, n: int, options: Any, charge_ceiling: float | None = None) -> DrivingRules:
        """The rules of :class:`~phev_marl.envs.options.EnvOptions` ``options`` with the ceiling ``charge_ceiling``
        (the env passes the one it applies itself, the controllers ``options.charge_ceiling``)."""
        return cls(n, options.mg1_start_threshold, options.mg1_min_load, options.mg1_min_on_s, charge_ceiling)

    def reset(self, idx: Any = slice(None)) -> None:
        """Episode start for the vehicles ``idx`` (default all): engine off, not blocked."""
        self.engine_on[idx] = False
        self.run_s[idx] = 0
        self.blocked[idx] = False

    def commands(self, a_mg1: np.ndarray, a_mg2: np.ndarray, soc_seen: np.ndarray | None = None,
                 soc_ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The simulator's commands ``(u_mg1, u_mg2)`` for actions in [-1, 1] (float64 arrays (N,)).

        With a charge ceiling, ``soc_seen`` (the SoC plus a stop's return) and ``soc_ref`` (the targets)
        are needed; ``a_mg2`` is never written (the returned MG2 command is a copy when the ceiling acts).
        """
        c1, c2 = sim_commands(a_mg1, a_mg2, self.engine_on, self.mg1_start_threshold, self.mg1_min_load,
                              engine_hold(self.engine_on, self.run_s, self.mg1_min_on_s))
        if self.charge_ceiling is not None:  # no engine charging at the ceiling
            if soc_seen is None or soc_ref is None:
                raise ValueError("DrivingRules with a charge ceiling needs soc_seen and soc_ref at every step.")
            np.copyto(self._u2, c2)
            np.add(soc_ref, self.charge_ceiling, out=self._ceiling)
            charge_guard(c1, self._u2, soc_seen, self._ceiling, self.blocked)
            c2 = self._u2
        return c1, c2

    def track(self, on: np.ndarray) -> np.ndarray:
        """After a step: record whether each engine ran (``on``, bool (N,)); returns the starts (off before, on now)."""
        start = on & ~self.engine_on
        track_engine(on, self.engine_on, self.run_s)
        return start
