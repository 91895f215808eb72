"""The one controller interface, an open-loop replay controller and batched candidate evaluation.

Every controller in :mod:`phev_marl.control` (and every learned policy loaded from a run directory)
is a callable ``controller(obs) -> (u_mg1, u_mg2)`` that :func:`phev_marl.sim.simulate` drives; an
optional ``reset(n_vehicles, cycle, vehicle)`` is called before the first step. :class:`Controller`
states that contract as a :class:`typing.Protocol` (defined in :mod:`phev_marl.sim.simulate`, which
drives it, and re-exported here); :class:`BaseController` is a convenient base with preallocated
command buffers.

Example:
    >>> import numpy as np
    >>> from phev_marl.control import from_actions
    >>> from phev_marl.sim import simulate
    >>> from phev_marl.cycles import load
    >>> cyc = load("udds").segment(0, 60)
    >>> ctrl = from_actions(np.zeros(cyc.n_steps), np.ones(cyc.n_steps))
    >>> res = simulate(ctrl, cyc, 0.3)
    >>> res.summary["mode_share_ev"]
    1.0
"""

from __future__ import annotations

from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._validate import integer
from phev_marl.control.controller import BaseController  # the base every controller shares (numpy only)
from phev_marl.sim.kernel import (F_CLAMP_CHANGE_W, F_FUEL_RATE_G_PER_S, F_MODE, F_P_BATT_INTERNAL_W, F_SHORTFALL_NM,
                                  F_SOC, MODE_SERIES)
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.simulate import INTERVENTION_TOL_W, Controller, ControllerInput, reset_if_resized
from phev_marl.sim.params import Vehicle

__all__ = ["BaseController", "CandidateEvaluator", "Controller", "OpenLoopController", "action_grid",
           "from_actions"]


class OpenLoopController(BaseController):
    """Replays a fixed action sequence, step by step (for DP solutions and brute-force searches).

    Args:
        u_mg1: commands of shape (T,) (the same for every vehicle) or (T, N) (one column per vehicle).
        u_mg2: same shape as ``u_mg1``.
        name: label used in tables.

    Raises:
        ValueError: the two sequences differ in shape, are not 1-D/2-D, contain NaN, or (at reset)
            are shorter than the cycle or have a different number of columns than vehicles.

    Example:
        >>> import numpy as np
        >>> ctrl = OpenLoopController(np.zeros(3), np.ones(3))
        >>> ctrl.n_steps
        3
    """

    name = "open_loop"

    def __init__(self, u_mg1: np.ndarray, u_mg2: np.ndarray, name: str = "open_loop") -> None:
        super().__init__()
        a1 = np.asarray(u_mg1, dtype=np.float64)
        a2 = np.asarray(u_mg2, dtype=np.float64)
        if a1.shape != a2.shape:
            raise ValueError(f"u_mg1 and u_mg2 must have the same shape, got {a1.shape} and {a2.shape}.")
        if a1.ndim not in (1, 2) or a1.shape[0] == 0:
            raise ValueError(f"actions must have shape (T,) or (T, N) with T >= 1, got {a1.shape}.")
        if not (np.all(np.isfinite(a1)) and np.all(np.isfinite(a2))):
            raise ValueError("actions contain NaN or inf; replay only finite command sequences.")
        self.u_mg1, self.u_mg2 = a1, a2
        self.name = name

    @property
    def n_steps(self) -> int:
        return int(self.u_mg1.shape[0])

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        super().reset(n, cycle, vehicle)
        steps = getattr(cycle, "n_steps", None)
        if steps is not None and steps > self.n_steps:
            raise ValueError(f"the action sequence has {self.n_steps} steps but the cycle {cycle.name!r} has "
                             f"{steps}; replay it on the cycle it was computed for.")
        if self.u_mg1.ndim == 2 and self.u_mg1.shape[1] != n:
            raise ValueError(f"the action sequence has {self.u_mg1.shape[1]} columns but {n} vehicles are "
                             "simulated; pass one column per vehicle or a 1-D sequence.")

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        reset_if_resized(self, obs, self._u1.size)
        self._u1[:] = self.u_mg1[obs.step]
        self._u2[:] = self.u_mg2[obs.step]
        return self._u1, self._u2


def from_actions(u_mg1: np.ndarray, u_mg2: np.ndarray, name: str = "open_loop") -> OpenLoopController:
    """An open-loop controller that replays ``(u_mg1[k], u_mg2[k])`` at step ``k``."""
    return OpenLoopController(u_mg1, u_mg2, name=name)


def action_grid(n_u1: int, n_u2: int) -> tuple[np.ndarray, np.ndarray]:
    """The full tensor grid of candidate commands: ``n_u1 x n_u2`` points of [-1, 1]^2, flattened.

    Both axes include -1, 0 (when odd) and 1: ``u_mg2 = 1`` is "MG2 covers the demand", ``u_mg1 = 0``
    is "engine off" unless the clutch closes.

    Raises:
        ValueError: fewer than 2 points on an axis.
    """
    for name, n in (("n_u1", n_u1), ("n_u2", n_u2)):
        integer(name, n, low=2, hint="points on [-1, 1]")
    g1 = np.linspace(-1.0, 1.0, int(n_u1))
    g2 = np.linspace(-1.0, 1.0, int(n_u2))
    u1, u2 = np.meshgrid(g1, g2, indexing="ij")
    return np.ascontiguousarray(u1.ravel()), np.ascontiguousarray(u2.ravel())


class CandidateEvaluator:
    """Evaluates a fixed set of candidate actions at one cycle point with batched kernel calls.

    Buffers are allocated once; :meth:`evaluate` writes the kernel outputs of every candidate into
    :attr:`buffer` (shape ``(N_FIELDS, n_candidates)``, rows named by ``kernel.FIELD_INDEX``) in one
    batched kernel call.

    Args:
        simulator: the shared :class:`~phev_marl.sim.Simulator`.
        u_mg1, u_mg2: candidate commands, shape (A,).

    Example:
        >>> from phev_marl.sim import Simulator
        >>> ev = CandidateEvaluator(Simulator(), *action_grid(3, 3))
        >>> buf = ev.evaluate(10.0, 0.0, 0.5)
        >>> buf.shape[1]
        9
    """

    def __init__(self, simulator: Simulator, u_mg1: np.ndarray, u_mg2: np.ndarray) -> None:
        self.sim = simulator
        self.u_mg1 = np.ascontiguousarray(u_mg1, dtype=np.float64)
        self.u_mg2 = np.ascontiguousarray(u_mg2, dtype=np.float64)
        if self.u_mg1.shape != self.u_mg2.shape or self.u_mg1.ndim != 1 or self.u_mg1.size == 0:
            raise ValueError(f"candidate commands must be two 1-D arrays of one shape, got {self.u_mg1.shape} "
                             f"and {self.u_mg2.shape}.")
        self.n = self.u_mg1.size
        self._out = StepOutput(self.n)
        self.buffer = self._out.buffer  # the kernel writes the result in place
        self._soc = np.zeros(self.n)
        self._v = np.zeros(1)
        self._a = np.zeros(1)

    def evaluate(self, speed_mps: float, accel_mps2: float, soc: float) -> np.ndarray:
        """Kernel outputs of every candidate from ``soc`` at this cycle point; returns :attr:`buffer`."""
        self._v[0] = speed_mps
        self._a[0] = accel_mps2
        self._soc.fill(soc)
        self.sim.step(self._v, self._a, self.u_mg1, self.u_mg2, self._soc, self._out, check=False)
        return self.buffer


CLAMP_TIE_BREAK_G_PER_S = 1e-9
"""Added to the cost of a candidate that a limit would change (``clamp_change_w`` above
:data:`~phev_marl.sim.simulate.INTERVENTION_TOL_W`), in g/s (about 4e-5 W of fuel): among candidates that
reach the same point to round-off (e.g. ``u_mg2 = -1`` with the clutch blocked, which MG2 tops up to the
demand, and ``u_mg2 = 1``), ECMS and DP then pick the one the limits leave alone, so their intervention
counts mean something. It cannot change a choice by more than that much fuel."""


def clamped_mask(buffer: np.ndarray) -> np.ndarray:
    """Candidates whose commanded point a limit would move by more than the intervention tolerance."""
    return buffer[F_CLAMP_CHANGE_W] > INTERVENTION_TOL_W


def feasible_mask(buffer: np.ndarray, tol_nm: float = 1e-6) -> np.ndarray:
    """Candidates that follow the cycle as well as the best one (least shortfall, within ``tol_nm``)."""
    short = buffer[F_SHORTFALL_NM]
    return short <= short.min() + tol_nm


def candidate_tables(simulator: Simulator, cycle: Any, u_mg1: np.ndarray, u_mg2: np.ndarray,
                     soc: float | None = None) -> dict[str, np.ndarray]:
    """Fuel and SoC change of every candidate at every step of a cycle, from one SoC.

    With the constant-voltage battery, a step's fuel and SoC change do not depend on the SoC as long
    as the step stays inside the SoC window (the simulator only intervenes at its edges), so these
    tables, computed once at the middle of the window by default, describe every state away from the
    edges. One batched kernel call per step.

    Returns:
        dict of (T, A) arrays: ``fuel_g``, ``dsoc``, ``p_batt_internal_w``, ``feasible`` (bool: the
        candidate follows the cycle as well as the best candidate of that step), ``clamped`` (bool:
        a limit would move it by more than the intervention tolerance, :func:`clamped_mask`),
        ``engine_on`` (bool: series or parallel mode, the engine runs).
    """
    cyc = _cycles.load(cycle)
    bat = simulator.vehicle.battery
    soc_eval = 0.5 * (bat.soc_min + bat.soc_max) if soc is None else float(soc)
    ev = CandidateEvaluator(simulator, u_mg1, u_mg2)
    steps, n = cyc.n_steps, ev.n
    fuel = np.empty((steps, n))
    dsoc = np.empty((steps, n))
    p_int = np.empty((steps, n))
    feas = np.empty((steps, n), dtype=bool)
    clamped = np.empty((steps, n), dtype=bool)
    engine_on = np.empty((steps, n), dtype=bool)
    dt = simulator.vehicle.dt_s
    for k in range(steps):
        buf = ev.evaluate(cyc.step_speed_mps[k], cyc.accel_mps2[k], soc_eval)
        fuel[k] = buf[F_FUEL_RATE_G_PER_S] * dt
        dsoc[k] = buf[F_SOC] - soc_eval
        p_int[k] = buf[F_P_BATT_INTERNAL_W]
        feas[k] = feasible_mask(buf)
        clamped[k] = clamped_mask(buf)
        engine_on[k] = buf[F_MODE] >= MODE_SERIES
    return {"fuel_g": fuel, "dsoc": dsoc, "p_batt_internal_w": p_int, "feasible": feas, "clamped": clamped,
            "engine_on": engine_on}
