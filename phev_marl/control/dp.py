"""The dynamic-programming (DP) optimum: the least SoC-corrected fuel any controller can reach on a cycle.

Backward DP over a SoC grid and a discretised action set (a tensor grid of ``(u_mg1, u_mg2)``), with
the end SoC constrained to ``>= initial SoC - soc_tol`` (``terminal="ge"``, default) or to
``|end - initial| <= soc_tol`` (``terminal="eq"``).

Method (docs/baselines.md has the full statement):

1. **Step tables.** With the constant-voltage battery, a step's fuel and SoC change for an action do
   not depend on the SoC as long as the step stays inside the SoC window (the simulator only steps in
   at the edges). So every candidate's fuel and delta-SoC is computed ONCE per step, with one batched
   kernel call at the middle of the window; transitions that would leave the window are infeasible.
   Candidates with more shortfall than the step's best are dropped.
2. **Pruning.** Per step only the Pareto front of (delta-SoC up, fuel down) is kept. This is exact
   when the cost-to-go is non-increasing in SoC, which holds for this terminal cost (non-increasing)
   as long as the upper SoC window edge does not bind (more charge never hurts then). ``prune=False``
   keeps every feasible candidate (exact without that assumption; slower).
3. **Backward recursion** (numba, parallel over the grid):
   ``J_k(s) = min_a fuel_k(a) + J_{k+1}(s + dsoc_k(a))`` with ``J_{k+1}`` interpolated linearly on the
   grid; a cell with an infeasible end is infeasible (conservative). Terminal cost 0 on the feasible
   end set (raw fuel, the default) or ``c * (s0 - s)`` with ``credit_surplus=True`` (``c`` = the
   SoC-correction price of :func:`phev_marl.sim.metrics.corrected_fuel_g`: corrected fuel).
4. **Forward pass** from the exact initial SoC (not a grid point), choosing at each step the action of
   least ``fuel + J_{k+1}(s + dsoc)``; then the action sequence is REPLAYED through
   :func:`phev_marl.sim.simulate` (an open-loop controller) for the true trajectory and fuel.

Example:
    >>> from phev_marl.control.dp import DPConfig, solve_dp
    >>> from phev_marl.cycles import load
    >>> res = solve_dp(load("udds").segment(0, 120), 0.3, DPConfig(soc_step=1e-3, n_u1=5, n_u2=5))
    >>> res.constraint_met
    True
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
from numba import njit, prange

from phev_marl import cycles as _cycles
from phev_marl._validate import integer, number
from phev_marl.control.base import CLAMP_TIE_BREAK_G_PER_S, action_grid, candidate_tables, from_actions
from phev_marl.sim.core import Simulator
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import SimResult, simulate

__all__ = ["DPConfig", "DPResult", "convergence_check", "solve_dp"]

_W_EPS = 1e-9          # interpolation weight below which a grid point is read as is
_EDGE_MARGIN = 1e-9    # SoC kept clear of the window edges (the kernel keeps a 1e-12 margin)


@dataclass(frozen=True)
class DPConfig:
    """Grid, action set and constraint of the DP.

    Attributes:
        soc_step: SoC grid resolution (1e-4 for the benchmark; 1e-3 is fine for tests).
        n_u1, n_u2: points per command of the action tensor grid on [-1, 1] (41 x 21 = 861 actions: with
            engine start costs the MG1 command needs the finer axis, 21 x 21 moved the fuel by 0.65 % when
            refined, 41 x 21 by 0.29 %; docs/baselines.md).
        terminal: ``"ge"``: end SoC >= initial - soc_tol; ``"eq"``: |end - initial| <= soc_tol.
        soc_tol: the end-SoC tolerance (SoC units). ``"eq"`` needs ``soc_tol >= soc_step``; give it
            more than ``T * soc_step`` (T = steps): the conservative interpolation (a cell next to an
            infeasible point is infeasible) can move each edge of the feasible set inwards by up to one
            grid step per step.
        credit_surplus: False (default): minimise raw fuel; the optimum ends at the initial SoC (within
            one grid step), so raw and corrected fuel agree. True: price the end SoC like the corrected
            fuel metric, i.e. minimise corrected fuel; the optimum then charges wherever charging is
            cheaper than the metric's price (docs/baselines.md: it ends near the top of the window).
        prune: keep only each step's Pareto front; None = True for ``"ge"``, False for ``"eq"``
            (where the cost-to-go is not monotone and pruning would not be exact).
        soc_bounds: (low, high) of the grid; None = the battery window. A narrower band is a state
            constraint (useful to keep brute-force tests small).
        parallel: run the backward recursion on all cores (off by default: on a busy 2-core machine
            the thread start-up per step costs more than it saves).
    """

    soc_step: float = 1e-4
    n_u1: int = 41
    n_u2: int = 21
    terminal: Literal["ge", "eq"] = "ge"
    soc_tol: float = 0.0
    credit_surplus: bool = False
    prune: bool | None = None
    soc_bounds: tuple[float, float] | None = None
    parallel: bool = False

    def __post_init__(self) -> None:
        number("DPConfig.soc_step", self.soc_step, low=0, low_open=True, high=0.05, hint="e.g. 1e-4")
        for name in ("n_u1", "n_u2"):
            integer(f"DPConfig.{name}", getattr(self, name), low=2)
        if self.terminal not in ("ge", "eq"):
            raise ValueError(f"DPConfig.terminal must be 'ge' or 'eq', got {self.terminal!r}.")
        number("DPConfig.soc_tol", self.soc_tol, low=0)
        if self.terminal == "eq" and self.soc_tol < self.soc_step:
            raise ValueError(f"DPConfig: terminal='eq' needs soc_tol >= soc_step so the end band holds a grid "
                             f"point; got soc_tol={self.soc_tol}, soc_step={self.soc_step}.")
        if self.soc_bounds is not None and not (len(self.soc_bounds) == 2 and self.soc_bounds[0] < self.soc_bounds[1]):
            raise ValueError(f"DPConfig.soc_bounds must be (low, high) with low < high, got {self.soc_bounds!r}.")

    @property
    def prune_actions(self) -> bool:
        return (self.terminal == "ge") if self.prune is None else bool(self.prune)


@dataclass
class DPResult:
    """The DP optimum and its replay.

    Attributes:
        config: the :class:`DPConfig` used.
        cycle_name, initial_soc: the problem.
        u_mg1, u_mg2: the optimal action sequence, shape (T,).
        result: the :class:`~phev_marl.sim.SimResult` of replaying it through ``simulate``.
        summary: ``result.summary`` (fuel, corrected fuel, end SoC, ...).
        objective_pred_g: the DP value ``J_0(soc0)`` (corrected or raw fuel, per ``credit_surplus``).
        objective_replay_g: the same objective evaluated on the replayed drive.
        soc_end_min, soc_end_max: the end-SoC constraint as enforced on the grid.
        constraint_met: the replayed end SoC satisfies the stated constraint.
        grid: dict with soc_low, soc_high, soc_step, n_points.
        n_actions: size of the action set; mean_kept_actions: after feasibility and pruning, per step.
        wall_time_s: dict of timings (tables, backward, forward, replay, total).
        soc_marginal_price_g: -dJ_0/dsoc at the initial SoC: grams of fuel the optimum saves per unit
            of extra initial SoC (the marginal price of charge at the optimum).
        soc_metric_price_g: grams per unit SoC that the corrected-fuel metric charges/credits.
    """

    config: DPConfig
    cycle_name: str
    initial_soc: float
    u_mg1: np.ndarray
    u_mg2: np.ndarray
    result: SimResult
    summary: dict[str, Any]
    objective_pred_g: float
    objective_replay_g: float
    soc_end_min: float
    soc_end_max: float
    constraint_met: bool
    grid: dict[str, float]
    n_actions: int
    mean_kept_actions: float
    soc_forward: np.ndarray
    wall_time_s: dict[str, float] = field(default_factory=dict)
    soc_marginal_price_g: float = float("nan")
    soc_metric_price_g: float = float("nan")

    def describe(self) -> dict[str, Any]:
        """A flat, printable/JSON-able description (no arrays)."""
        s = self.summary
        return {
            "cycle": self.cycle_name, "initial_soc": self.initial_soc, "terminal": self.config.terminal,
            "soc_tol": self.config.soc_tol, "soc_end_min": self.soc_end_min, "soc_end_max": self.soc_end_max,
            "soc_end_replayed": s["soc_end"], "constraint_met": self.constraint_met,
            "grid_soc_low": self.grid["soc_low"], "grid_soc_high": self.grid["soc_high"],
            "grid_soc_step": self.grid["soc_step"], "grid_points": int(self.grid["n_points"]),
            "n_u1": self.config.n_u1, "n_u2": self.config.n_u2, "n_actions": self.n_actions,
            "pruned": self.config.prune_actions, "mean_kept_actions": self.mean_kept_actions,
            "credit_surplus": self.config.credit_surplus,
            "objective_pred_g": self.objective_pred_g, "objective_replay_g": self.objective_replay_g,
            "fuel_g": s["fuel_total_g"], "fuel_l_per_100km": s["fuel_total_l_per_100km"],
            "fuel_corrected_g": s["fuel_total_corrected_g"],
            "fuel_corrected_l_per_100km": s["fuel_total_corrected_l_per_100km"],
            "fuel_map_g": s["fuel_g"], "engine_start_fuel_g": s["engine_start_fuel_g"],
            "engine_starts": s["engine_starts"], "shortfall_steps": s["shortfall_steps"],
            "clamp_count": s["clamp_count"], "soc_marginal_price_g": self.soc_marginal_price_g,
            "soc_metric_price_g": self.soc_metric_price_g, **{f"time_{k}_s": v for k, v in self.wall_time_s.items()},
        }


# --------------------------------------------------------------------------------------------- numba
@njit(cache=True, inline="always")
def _interp(J, g0, h, m, t):
    """Linear interpolation of J (grid g0 + j h, m points) at t; inf outside or next to an infeasible point."""
    x = (t - g0) / h
    if x < -_W_EPS or x > (m - 1) + _W_EPS:
        return np.inf
    i = int(math.floor(x))
    if i < 0:
        i = 0
    if i > m - 2:
        i = m - 2
    w = x - i
    if w <= _W_EPS:
        return J[i]
    if w >= 1.0 - _W_EPS:
        return J[i + 1]
    v0 = J[i]
    v1 = J[i + 1]
    if v0 == np.inf or v1 == np.inf:
        return np.inf
    return v0 + w * (v1 - v0)


_BLOCK = 512


@njit(cache=True, inline="always")
def _block(nxt, cur, lo_j, hi_j, q, w, f):
    """cur[j] = min(cur[j], f + J_next(j + q + w)) for j in [lo_j, hi_j), the grid shift of one action."""
    m = nxt.size
    j0 = max(lo_j, -q)
    if w <= _W_EPS:
        j1 = min(hi_j, m - q)
        for j in range(j0, j1):
            c = f + nxt[j + q]
            if c < cur[j]:
                cur[j] = c
    else:
        j1 = min(hi_j, m - 1 - q)
        for j in range(j0, j1):
            # inf in either neighbour gives inf (w in (0, 1)): an infeasible cell stays infeasible.
            c = f + (1.0 - w) * nxt[j + q] + w * nxt[j + q + 1]
            if c < cur[j]:
                cur[j] = c


@njit(cache=True)
def _shifts(dsoc, h, q, w):
    """Each action moves grid point j to j + q + w (q integer, 0 <= w < 1): the same for every j."""
    for a in range(dsoc.size):
        x = dsoc[a] / h
        qa = math.floor(x)
        wa = x - qa
        if wa >= 1.0 - _W_EPS:
            qa += 1
            wa = 0.0
        q[a] = qa
        w[a] = wa


@njit(cache=True, parallel=True)
def _backward_step_parallel(nxt, cur, q, w, fuel):
    m = cur.size
    n_blocks = (m + _BLOCK - 1) // _BLOCK
    for b in prange(n_blocks):
        lo_j = b * _BLOCK
        hi_j = min(m, lo_j + _BLOCK)
        for j in range(lo_j, hi_j):
            cur[j] = np.inf
        for a in range(q.size):
            _block(nxt, cur, lo_j, hi_j, q[a], w[a], fuel[a])


@njit(cache=True)
def _backward_step_serial(nxt, cur, q, w, fuel):
    m = cur.size
    for j in range(m):
        cur[j] = np.inf
    for a in range(q.size):
        _block(nxt, cur, 0, m, q[a], w[a], fuel[a])


def _backward(J, h, offsets, split, dsoc, fuel, start_g, parallel):
    """J[k, e] from J[k+1, :] for k = T-1 .. 0 (J[T] holds the terminal cost); e = 1 if the engine ran in
    the step before. Step k's actions are ``offsets[k] .. split[k]`` (engine off) and
    ``split[k] .. offsets[k+1]`` (engine on, landing in state 1):

        J_k(s, e) = min( min_off f_a + J_{k+1}(s + d_a, 0),  min_on f_a + start_g (1 - e) + J_{k+1}(s + d_a, 1) )
    """
    q = np.empty(dsoc.size, dtype=np.int64)
    w = np.empty(dsoc.size)
    _shifts(dsoc, h, q, w)
    step = _backward_step_parallel if parallel else _backward_step_serial
    best_on = np.empty(J.shape[2])
    for k in range(offsets.size - 2, -1, -1):
        a0, a_mid, a1 = offsets[k], split[k], offsets[k + 1]
        step(J[k + 1, 0], J[k, 0], q[a0:a_mid], w[a0:a_mid], fuel[a0:a_mid])      # best engine-off action
        step(J[k + 1, 1], best_on, q[a_mid:a1], w[a_mid:a1], fuel[a_mid:a1])      # best engine-on action
        np.minimum(J[k, 0], best_on, out=J[k, 1])
        np.minimum(J[k, 0], best_on + start_g, out=J[k, 0])


@njit(cache=True)
def _forward(J, g0, h, offsets, split, dsoc, fuel, start_g, soc0, chosen, soc_path):
    """Greedy on the cost-to-go from the exact initial SoC and the engine off; returns False if no finite
    path exists."""
    n_steps = offsets.size - 1
    m = J.shape[2]
    s = soc0
    e = 0
    for k in range(n_steps):
        soc_path[k] = s
        best = np.inf
        best_a = -1
        for a in range(offsets[k], offsets[k + 1]):
            on = 1 if a >= split[k] else 0
            c = fuel[a] + _interp(J[k + 1, on], g0, h, m, s + dsoc[a])
            if on == 1 and e == 0:
                c += start_g
            if c < best:
                best = c
                best_a = a
        if best_a < 0:
            return False
        chosen[k] = best_a
        e = 1 if best_a >= split[k] else 0
        s = s + dsoc[best_a]
    soc_path[n_steps] = s
    return True


# --------------------------------------------------------------------------------------------- solver
def _prune(d: np.ndarray, f: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Pareto front of (delta-SoC up, fuel down): sort by delta-SoC descending, keep strict fuel drops."""
    order = np.lexsort((f, -d))
    d, f, idx = d[order], f[order], idx[order]
    running = np.minimum.accumulate(f)
    keep = np.ones(f.size, dtype=bool)
    keep[1:] = f[1:] < running[:-1] - 1e-12
    return d[keep], f[keep], idx[keep]


def solve_dp(cycle: Any, initial_soc: float, config: DPConfig | None = None, vehicle: Vehicle | None = None,
             simulator: Simulator | None = None, terminal_soc: float | None = None) -> DPResult:
    """Solve the DP on ``cycle`` from ``initial_soc`` and replay the optimum through ``simulate``.

    Args:
        cycle: a :class:`~phev_marl.cycles.DriveCycle`, a shipped name or a CSV path.
        initial_soc: the initial SoC, inside the battery window (and inside ``config.soc_bounds``).
        terminal_soc: the end SoC the constraint refers to (``config.terminal``, ``config.soc_tol``):
            None = ``initial_soc`` (charge-sustaining). Any SoC inside the DP grid: "start at SoC0, end
            at (at least) SoC_end", the optimum a method that ended at SoC_end is measured against
            (``phev-marl compare``'s same-SoC gap); the fuel is non-increasing as it falls (tested).
        config: grid, action set and constraint (defaults: :class:`DPConfig`).
        vehicle, simulator: the vehicle (reference car by default) or a built simulator.

    Raises:
        ValueError: ``initial_soc`` outside the window or the grid bounds, bounds outside the battery
            window, or no action sequence meets the end-SoC constraint.
    """
    cfg = config if config is not None else DPConfig()
    t_start = time.perf_counter()
    sim = simulator if simulator is not None else Simulator(vehicle)
    veh = sim.vehicle
    bat = veh.battery
    cyc = _cycles.load(cycle)
    soc0 = float(initial_soc)
    if not (math.isfinite(soc0) and bat.soc_min < soc0 < bat.soc_max):
        raise ValueError(f"initial_soc {initial_soc!r} lies outside the SoC window [{bat.soc_min}, {bat.soc_max}]; "
                         "pick a value inside it.")
    lo = bat.soc_min + _EDGE_MARGIN
    hi = bat.soc_max - _EDGE_MARGIN
    if cfg.soc_bounds is not None:
        b_lo, b_hi = float(cfg.soc_bounds[0]), float(cfg.soc_bounds[1])
        if b_lo < bat.soc_min or b_hi > bat.soc_max:
            raise ValueError(f"DPConfig.soc_bounds {cfg.soc_bounds} must lie inside the battery window "
                             f"[{bat.soc_min}, {bat.soc_max}].")
        lo, hi = max(lo, b_lo), min(hi, b_hi)
    if not lo <= soc0 <= hi:
        raise ValueError(f"initial_soc {soc0} lies outside the DP grid [{lo}, {hi}]; widen DPConfig.soc_bounds.")
    target = soc0 if terminal_soc is None else float(terminal_soc)
    if not (math.isfinite(target) and lo <= target <= hi):
        raise ValueError(f"terminal_soc {terminal_soc!r} lies outside the DP grid [{lo}, {hi}]; pick an end SoC "
                         "inside it (or widen DPConfig.soc_bounds).")
    m = int(round((hi - lo) / cfg.soc_step)) + 1
    h = (hi - lo) / (m - 1)

    # 1. Step tables (one batched kernel call per step) and 2. feasibility + pruning.
    u1, u2 = action_grid(cfg.n_u1, cfg.n_u2)
    tables = candidate_tables(sim, cyc, u1, u2)
    t_tables = time.perf_counter()
    steps = cyc.n_steps
    offsets = np.zeros(steps + 1, dtype=np.int64)
    split = np.zeros(steps, dtype=np.int64)
    d_parts, f_parts, i_parts = [], [], []
    for k in range(steps):
        # Engine-off actions first, then engine-on ones (they land in different engine states, so each
        # group is pruned on its own: within a group the next state is the same).
        split[k] = offsets[k]
        for on in (False, True):
            idx = np.flatnonzero(tables["feasible"][k] & (tables["engine_on"][k] == on))
            # Fuel plus the clamp tie-break (base.CLAMP_TIE_BREAK_G_PER_S x dt, at most 1e-9 g a step).
            d = tables["dsoc"][k, idx]
            f = tables["fuel_g"][k, idx] + CLAMP_TIE_BREAK_G_PER_S * veh.dt_s * tables["clamped"][k, idx]
            if cfg.prune_actions:
                d, f, idx = _prune(d, f, idx)
            d_parts.append(d)
            f_parts.append(f)
            i_parts.append(idx)
            if not on:
                split[k] = offsets[k] + idx.size
        offsets[k + 1] = split[k] + i_parts[-1].size
    dsoc = np.ascontiguousarray(np.concatenate(d_parts))
    fuel = np.ascontiguousarray(np.concatenate(f_parts))
    act = np.concatenate(i_parts)

    # Terminal cost on the grid.
    grid = lo + h * np.arange(m)
    price = corrected_fuel_g(0.0, 1.0, 0.0, veh)  # fuel grams per unit of SoC: the corrected-fuel price (metrics)
    ok = grid >= target - cfg.soc_tol - 1e-12
    if cfg.terminal == "eq":
        ok &= grid <= target + cfg.soc_tol + 1e-12
    if not ok.any():
        raise ValueError(f"no grid point satisfies the end-SoC constraint (terminal={cfg.terminal!r}, "
                         f"soc_tol={cfg.soc_tol}); widen soc_tol or the grid.")
    start_g = veh.engine.start_fuel_g
    J = np.empty((steps + 1, 2, m))
    J[steps, :] = np.where(ok, price * (soc0 - grid) if cfg.credit_surplus else 0.0, np.inf)
    soc_end_min = float(grid[np.flatnonzero(ok)[0]])
    soc_end_max = float(grid[np.flatnonzero(ok)[-1]])

    # 3. Backward recursion.
    _backward(J, h, offsets, split, dsoc, fuel, start_g, cfg.parallel)
    t_back = time.perf_counter()

    # 4. Forward pass from the exact initial SoC, then replay.
    chosen = np.zeros(steps, dtype=np.int64)
    soc_path = np.zeros(steps + 1)
    if not _forward(J, lo, h, offsets, split, dsoc, fuel, start_g, soc0, chosen, soc_path):
        raise ValueError(f"DP found no action sequence on {cyc.name!r} from SoC {soc0} that ends with SoC in "
                         f"[{soc_end_min:.4f}, {soc_end_max:.4f}] inside [{lo:.4f}, {hi:.4f}]; loosen soc_tol or "
                         "widen soc_bounds.")
    pred = float(_interp_py(J[0, 0], lo, h, soc0))
    # Marginal value of initial SoC at the optimum (g of fuel per unit SoC), by a central difference.
    delta = 5 * h
    j_up, j_dn = _interp_py(J[0, 0], lo, h, soc0 + delta), _interp_py(J[0, 0], lo, h, soc0 - delta)
    marginal = float((j_dn - j_up) / (2 * delta)) if math.isfinite(j_up) and math.isfinite(j_dn) else float("nan")
    t_fwd = time.perf_counter()
    a_idx = act[chosen]
    seq_u1, seq_u2 = u1[a_idx].copy(), u2[a_idx].copy()
    res = simulate(from_actions(seq_u1, seq_u2, name="dp"), cyc, soc0, simulator=sim)
    t_rep = time.perf_counter()
    summ = res.summary
    soc_end = summ["soc_end"]
    replay_obj = summ["fuel_total_corrected_g"] if cfg.credit_surplus else summ["fuel_total_g"]
    # Tolerance for round-off between the summed table deltas and the replayed SoC.
    eps = 1e-9
    met = soc_end >= target - cfg.soc_tol - eps
    if cfg.terminal == "eq":
        met = met and soc_end <= target + cfg.soc_tol + eps
    if cfg.soc_bounds is not None:
        met = met and bool(np.all(res.trace["soc"] >= lo - eps) and np.all(res.trace["soc"] <= hi + eps))
    timings = {"tables": t_tables - t_start, "backward": t_back - t_tables, "forward": t_fwd - t_back,
               "replay": t_rep - t_fwd, "total": t_rep - t_start}
    return DPResult(cfg, cyc.name, soc0, seq_u1, seq_u2, res, summ, pred, float(replay_obj), soc_end_min,
                    soc_end_max, bool(met), {"soc_low": lo, "soc_high": hi, "soc_step": h, "n_points": m},
                    int(u1.size), float(offsets[-1] / steps), soc_path, timings, marginal, float(price))


def dp_fuel_to_end_soc(cycle: Any, initial_soc: float, soc_end: float, config: DPConfig | None = None,
                       simulator: Simulator | None = None) -> float:
    """The DP optimum's raw fuel (with starts, L/100 km) from ``initial_soc`` to (at least) ``soc_end``,
    the end SoC limited to the DP grid: what a method that ended at ``soc_end`` is measured against
    (the same-SoC gap of ``compare`` and of the trainer's end-of-run table; docs/metrics.md)."""
    cfg = config if config is not None else DPConfig()
    sim = simulator if simulator is not None else Simulator()
    bat = sim.vehicle.battery
    lo, hi = bat.soc_min + _EDGE_MARGIN, bat.soc_max - _EDGE_MARGIN
    if cfg.soc_bounds is not None:
        lo, hi = max(lo, float(cfg.soc_bounds[0])), min(hi, float(cfg.soc_bounds[1]))
    target = min(max(float(soc_end), lo), hi)
    return float(solve_dp(cycle, initial_soc, cfg, simulator=sim, terminal_soc=target).summary["fuel_total_l_per_100km"])


def _interp_py(J: np.ndarray, g0: float, h: float, t: float) -> float:
    return float(_interp(J, g0, h, J.size, t))


def convergence_check(cycle: Any, initial_soc: float, config: DPConfig | None = None, vehicle: Vehicle | None = None,
                      refine_grid: float = 2.0, refine_actions: int = 2, threshold_pct: float = 0.5) -> dict[str, Any]:
    """Solve at ``config`` and at a refined grid (soc_step / refine_grid) and action set
    (``(n - 1) * refine_actions + 1`` points per command, a superset); report the relative change.

    Returns:
        dict with the objective of each solve (``objective_g``, ``objective_refined_g``), the change
        in % of the base, per refinement (``change_grid_pct``, ``change_actions_pct``), and
        ``converged`` (every |change| < threshold_pct).
    """
    cfg = config if config is not None else DPConfig()
    sim = Simulator(vehicle)
    base = solve_dp(cycle, initial_soc, cfg, simulator=sim)
    cfg_g = DPConfig(**{**asdict(cfg), "soc_step": cfg.soc_step / refine_grid})
    cfg_a = DPConfig(**{**asdict(cfg), "n_u1": (cfg.n_u1 - 1) * refine_actions + 1,
                        "n_u2": (cfg.n_u2 - 1) * refine_actions + 1})
    fine_g = solve_dp(cycle, initial_soc, cfg_g, simulator=sim)
    fine_a = solve_dp(cycle, initial_soc, cfg_a, simulator=sim)
    b = base.objective_replay_g

    def pct(x: float) -> float:
        return float((x - b) / b * 100.0)

    out = {
        "objective_g": b,
        "objective_grid_refined_g": fine_g.objective_replay_g,
        "objective_actions_refined_g": fine_a.objective_replay_g,
        "change_grid_pct": pct(fine_g.objective_replay_g),
        "change_actions_pct": pct(fine_a.objective_replay_g),
        "threshold_pct": threshold_pct,
        "base": base.describe(), "grid_refined": fine_g.describe(), "actions_refined": fine_a.describe(),
    }
    out["converged"] = bool(abs(out["change_grid_pct"]) < threshold_pct and abs(out["change_actions_pct"]) < threshold_pct)
    return out
