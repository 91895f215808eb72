"""Drive a cycle with a controller, for one vehicle or a batch, and summarise it.

A controller is any callable ``controller(obs) -> (u_mg1, u_mg2)`` where ``obs`` is a
:class:`ControllerInput` (arrays of shape (N,)) and the two commands are arrays of shape (N,) in
[-1, 1]. An optional ``controller.reset(n_vehicles, cycle, vehicle)`` is called before the first step.
:class:`Controller` states this contract (the one definition; ``phev_marl.control`` re-exports it), and
:func:`reset_if_resized` is the one guard for a controller called without that reset.

:func:`simulate` records every output of every step unless asked for less (``record="summary"``:
only the summaries, accumulated step by step by :class:`SummaryAccumulator`, the same floats).

Example:
    >>> from phev_marl.sim import simulate, ThermostatController
    >>> res = simulate(ThermostatController(), "udds", initial_soc=0.3)
    >>> sorted(k for k in res.summary if k.startswith("fuel"))[:2]
    ['fuel_corrected_g', 'fuel_corrected_l_per_100km']
    >>> simulate(ThermostatController(), "udds", 0.3, record="summary").summary == res.summary
    True
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np
from numba import njit, vectorize

from phev_marl import cycles as _cycles
from phev_marl.sim import kernel as _k
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.metrics import corrected_fuel_g, fuel_l_per_100km, soc_error_pct
from phev_marl.sim.params import Vehicle

Controller = Callable[["ControllerInput"], tuple[np.ndarray, np.ndarray]]

ENERGY_SINKS = ("p_wheel_w", "loss_eng_w", "loss_mg1_w", "loss_mg2_w", "loss_batt_w", "p_brake_w", "p_aux_w")
ENERGY_SOURCES = ("p_fuel_w", "p_batt_internal_w")

INTERVENTION_TOL_W = 1.0
"""A clamped step is an *intervention* when a limit moved the commanded point by more than this
(``clamp_change_w``), else an *adjustment* (round-off-sized top-ups, ~1e-9 W). docs/metrics.md."""
_EVENT_BITS = _k.B_MAP | _k.B_OVERSPEED     # map-range and over-speed events are counted apart


@dataclass
class ControllerInput:
    """What a controller sees before step ``k``: the demand of the step to come and the state.

    Arrays have shape (N,) and are updated in place every step (copy them to keep them).
    """

    step: int
    time_s: float
    t_dem_nm: np.ndarray
    p_dem_w: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    soc: np.ndarray
    progress: float
    vehicle: Vehicle
    last: StepOutput | None = None


@runtime_checkable
class Controller(Protocol):
    """What :func:`simulate` drives: ``(ControllerInput) -> (u_mg1 (N,), u_mg2 (N,))``.

    ``reset(n, cycle, vehicle)`` is called once before the first step of every drive.
    """

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None: ...

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]: ...


def reset_if_resized(controller: Any, obs: ControllerInput, n_ready: int) -> None:
    """``controller.reset(N, None, obs.vehicle)`` when it is set up for ``n_ready`` vehicles but ``obs``
    holds N: a controller called directly, without :func:`simulate`'s reset, still runs."""
    if n_ready != obs.soc.size:
        controller.reset(obs.soc.size, None, obs.vehicle)


@dataclass
class SimResult:
    """Time series and summaries of a simulated drive.

    Attributes:
        trace: field name -> array (T, N) (or (T,) for a single vehicle) of every kernel output,
            plus ``u_mg1`` / ``u_mg2`` (the commands as given) and ``soc_start`` (SoC before each step);
            only the names asked for with ``simulate(record=[...])``, and empty with ``record="summary"``.
        summary: a dict for a single vehicle, a list of dicts for a batch (see :func:`summarize`); the
            same whatever ``record`` was.
        time_s: start time of each step, shape (T,).
    """

    trace: dict[str, np.ndarray]
    summary: Any
    time_s: np.ndarray
    cycle_name: str | tuple[str, ...]  # a tuple, one per vehicle, for a batch of cycles
    distance_km: float | tuple[float, ...]
    n_vehicles: int
    single: bool = field(default=False)


class ConstantController:
    """Always the same commands (a trivial controller for tests and the CLI)."""

    def __init__(self, u_mg1: float = 0.0, u_mg2: float = 1.0) -> None:
        self.u_mg1, self.u_mg2 = float(u_mg1), float(u_mg2)
        self._u1 = self._u2 = np.zeros(0)

    def reset(self, n: int, cycle, vehicle) -> None:
        self._u1 = np.full(n, self.u_mg1)
        self._u2 = np.full(n, self.u_mg2)

    def __call__(self, obs: ControllerInput):
        reset_if_resized(self, obs, self._u1.size)
        return self._u1, self._u2


class ThermostatController:
    """A simple charge-sustaining rule: MG2 drives, the engine generates in series below a SoC band.

    The engine turns on (``u_mg1 = u_gen``) when SoC falls below ``soc_on`` and off above ``soc_off``.
    MG2 covers the demand (``u_mg2 = 1``); the simulator adds the engine in parallel only when MG2 is
    saturated. This is the CLI's demonstration controller, not the paper's rule-based baseline.
    """

    def __init__(self, soc_on: float = 0.27, soc_off: float = 0.31, u_gen: float = 0.35) -> None:
        if not soc_on < soc_off:
            raise ValueError(f"soc_on ({soc_on}) must be below soc_off ({soc_off}).")
        self.soc_on, self.soc_off, self.u_gen = soc_on, soc_off, u_gen
        self._on = np.zeros(0, dtype=bool)

    def reset(self, n: int, cycle, vehicle) -> None:
        self._on = np.zeros(n, dtype=bool)
        self._u1 = np.zeros(n)
        self._u2 = np.ones(n)

    def __call__(self, obs: ControllerInput):
        reset_if_resized(self, obs, self._on.size)
        self._on |= obs.soc < self.soc_on
        self._on &= ~(obs.soc > self.soc_off)
        np.multiply(self._on, self.u_gen, out=self._u1)
        return self._u1, self._u2


def _step_residual_w(p_fuel_w, p_batt_internal_w, p_wheel_w, loss_eng_w, loss_mg1_w, loss_mg2_w, loss_batt_w,
                     p_brake_w, p_aux_w):
    """One step's energy balance [W]: the sources minus the sinks, each summed in the order of the tuples."""
    return (p_fuel_w + p_batt_internal_w) - (p_wheel_w + loss_eng_w + loss_mg1_w + loss_mg2_w + loss_batt_w
                                             + p_brake_w + p_aux_w)


assert tuple(inspect.signature(_step_residual_w).parameters) == ENERGY_SOURCES + ENERGY_SINKS
# One formula, compiled twice: inlined into the summary's accumulation loop, and as a ufunc over traces.
_residual_one = njit(inline="always")(_step_residual_w)  # cached as part of _accumulate
_residual_ufunc = vectorize(cache=True)(_step_residual_w)


def energy_residual_w(fields: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per-step energy balance: fuel + battery internal power - (wheel + every loss + brake + aux)."""
    return _residual_ufunc(*(fields[k] for k in ENERGY_SOURCES + ENERGY_SINKS))


HEAT_SINKS = ("heat_exhaust_w", "heat_stored_w", "heat_rejected_w")


def engine_heat_residual_w(fields: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per-step balance of the engine loss: ``loss_eng_w`` - (exhaust + stored + rejected heat), [W]
    (docs/model.md, "The energy audit"); round-off when the thermal state closes."""
    return fields["loss_eng_w"] - (fields["heat_exhaust_w"] + fields["heat_stored_w"] + fields["heat_rejected_w"])


def sequential_sum(x: np.ndarray) -> np.ndarray:
    """Sum over steps (axis 0) in step order: the same float as a running ``total += value`` over the
    steps (what :class:`SummaryAccumulator` does; numpy's pairwise ``sum`` would differ by round-off)."""
    return np.cumsum(x, axis=0)[-1]


# The kernel outputs the summary reads (the rest of a step's buffer is ignored).
SUMMARY_FIELDS: tuple[str, ...] = ("fuel_rate_g_per_s", "soc", "clamp_flags", "clamp_change_w", "mode",
                                   "shortfall_nm", "p_dem_w", "p_loss_w") + ENERGY_SOURCES + ENERGY_SINKS
# Running totals per vehicle: columns of SummaryAccumulator.sums (float) and .counts (int).
_SUM_FUEL_G, _SUM_RESIDUAL_W, _SUM_SHORTFALL_J, _SUM_LOSS_J = range(4)
_CNT_CLAMP, _CNT_SHORTFALL, _CNT_STARTS, _CNT_MODE, _CNT_INTERVENTION, _CNT_ADJUSTMENT, _CNT_BIT = 0, 1, 2, 3, 6, 7, 8
# (modes in columns 3-5, clamp bits from column 8)
_N_BITS = len(_k.CLAMP_BITS)
_CNT_MAP = _CNT_BIT + _k.B_MAP.bit_length() - 1  # the map_range bit's count
assert tuple(_k.CLAMP_BITS.values()) == tuple(1 << j for j in range(_N_BITS)), "bit j of clamp_flags is 1 << j"
_NOT_MAP = ~_k.B_MAP
_NOT_EVENT = ~_EVENT_BITS
_CNT_OVERSPEED = _CNT_BIT + _k.B_OVERSPEED.bit_length() - 1  # the over_speed bit's count
_SHORTFALL_TOL_NM = 1e-6  # docs/metrics.md, shortfall_steps


@njit(cache=True)
def _accumulate(dt_s, b, sums, peak, counts, engine_on, soc_end):
    """Add one step, the kernel's output buffer ``b`` of shape (N_FIELDS, N), to the totals of N vehicles.

    Sums start at -0.0, so that the first step's addition returns its value unchanged (a ``cumsum``'s
    first element); every later one is ``total = total + x``, the float :func:`sequential_sum` gives.
    Reading ``b`` whole is faster than 16 strided rows (22 against 35 us a step at N = 4096).
    """
    for i in range(b.shape[1]):
        sums[i, _SUM_FUEL_G] += b[_k.F_FUEL_RATE_G_PER_S, i] * dt_s
        r = _residual_one(b[_k.F_P_FUEL_W, i], b[_k.F_P_BATT_INTERNAL_W, i], b[_k.F_P_WHEEL_W, i],
                          b[_k.F_LOSS_ENG_W, i], b[_k.F_LOSS_MG1_W, i], b[_k.F_LOSS_MG2_W, i],
                          b[_k.F_LOSS_BATT_W, i], b[_k.F_P_BRAKE_W, i], b[_k.F_P_AUX_W, i])
        sums[i, _SUM_RESIDUAL_W] += r
        r = abs(r)
        if r > peak[i] or r != r:  # as np.max: NaN wins
            peak[i] = r
        gap = b[_k.F_P_DEM_W, i] - b[_k.F_P_WHEEL_W, i]
        if not (gap >= 0.0 or gap != gap):  # as np.maximum(gap, 0.0)
            gap = 0.0
        sums[i, _SUM_SHORTFALL_J] += gap * dt_s
        sums[i, _SUM_LOSS_J] += b[_k.F_P_LOSS_W, i] * dt_s
        f = np.int64(b[_k.F_CLAMP_FLAGS, i])
        if f:  # most steps clamp nothing
            if f & _NOT_MAP:
                counts[i, _CNT_CLAMP] += 1
            if f & _NOT_EVENT:  # a limit changed the commanded point: by more than the tolerance, or round-off
                if b[_k.F_CLAMP_CHANGE_W, i] > INTERVENTION_TOL_W:
                    counts[i, _CNT_INTERVENTION] += 1
                else:
                    counts[i, _CNT_ADJUSTMENT] += 1
            for j in range(_N_BITS):
                counts[i, _CNT_BIT + j] += (f >> j) & 1
        if b[_k.F_SHORTFALL_NM, i] > _SHORTFALL_TOL_NM:
            counts[i, _CNT_SHORTFALL] += 1
        m = b[_k.F_MODE, i]
        on = m >= _k.MODE_SERIES
        if on and not engine_on[i]:
            counts[i, _CNT_STARTS] += 1
        engine_on[i] = on
        if m == _k.MODE_EV:
            counts[i, _CNT_MODE + _k.MODE_EV] += 1
        elif m == _k.MODE_SERIES:
            counts[i, _CNT_MODE + _k.MODE_SERIES] += 1
        elif m == _k.MODE_PARALLEL:
            counts[i, _CNT_MODE + _k.MODE_PARALLEL] += 1
        soc_end[i] = b[_k.F_SOC, i]


class SummaryAccumulator:
    """The summaries of N vehicles, accumulated one step at a time (definitions: docs/metrics.md).

    :func:`simulate` feeds it every step's output buffer, whatever it records; :func:`summarize`
    feeds it a recorded trace step by step. Both give the same floats, bit for bit, as a ``cumsum``
    over the trace would. Nothing is allocated per step.

    Args:
        n: number of vehicles.
        dt_s: step length [s].

    Example:
        >>> from phev_marl.sim import Simulator, load_vehicle
        >>> from phev_marl.sim.simulate import SummaryAccumulator
        >>> sim = Simulator()
        >>> acc = SummaryAccumulator(1, sim.vehicle.dt_s)
        >>> out = sim.step(10.0, 0.5, [0.0], [1.0], [0.3])
        >>> acc.add_step(out.buffer); acc.add_step(out.buffer)
        >>> acc.summaries([0.3], 0.02, sim.vehicle)[0]["mode_share_ev"]
        1.0
    """

    def __init__(self, n: int, dt_s: float) -> None:
        self.n, self.dt_s, self.steps = int(n), float(dt_s), 0
        self.sums = np.full((self.n, 4), -0.0)
        self.peak = np.full(self.n, -np.inf)  # max |energy residual| [W]
        self.counts = np.zeros((self.n, _CNT_BIT + _N_BITS), dtype=np.int64)
        self.engine_on = np.zeros(self.n, dtype=np.bool_)
        self.soc_end = np.full(self.n, np.nan)

    def add_step(self, buffer: np.ndarray) -> None:
        """Add the next step: a kernel output buffer of shape (N_FIELDS, N) (``StepOutput.buffer``)."""
        if buffer.shape != (_k.N_FIELDS, self.n) or buffer.dtype != np.float64:
            raise ValueError(f"buffer must be a float64 array of shape ({_k.N_FIELDS}, {self.n}), "
                             f"got {buffer.dtype} {buffer.shape}.")
        _accumulate(self.dt_s, buffer, self.sums, self.peak, self.counts, self.engine_on, self.soc_end)
        self.steps += 1

    def add(self, trace: Mapping[str, np.ndarray]) -> None:
        """Add the steps of a trace: (at least) :data:`SUMMARY_FIELDS` -> arrays of shape (T, N), or (T,)
        when N = 1, in step order."""
        rows = {}
        for name in SUMMARY_FIELDS:
            a = np.asarray(trace[name], dtype=np.float64)
            rows[name] = a.reshape(-1, 1) if a.ndim == 1 and self.n == 1 else a
            if rows[name].shape != (rows[SUMMARY_FIELDS[0]].shape[0], self.n):
                raise ValueError(f"trace[{name!r}] has shape {a.shape}; expected (T, {self.n}), T steps of "
                                 f"{self.n} vehicles, with the T of {SUMMARY_FIELDS[0]!r}.")
        step = _k.output_buffer(self.n)
        for k in range(rows[SUMMARY_FIELDS[0]].shape[0]):
            for name, a in rows.items():
                step[_k.FIELD_INDEX[name]] = a[k]
            self.add_step(step)

    def summaries(self, initial_soc, distance_km: float | np.ndarray, vehicle: Vehicle) -> list[dict[str, float]]:
        """One dict per vehicle (docs/metrics.md), from the steps added so far (``distance_km``: one
        distance, or one per vehicle)."""
        if self.steps == 0:
            raise ValueError("no steps were added; the summary of an empty drive is undefined.")
        soc0 = np.asarray(initial_soc, dtype=np.float64).reshape(-1).tolist()
        if len(soc0) != self.n:
            raise ValueError(f"initial_soc has {len(soc0)} values, expected {self.n} (one per vehicle).")
        eta = vehicle.charge_equivalent_efficiency
        dt_s, steps = self.dt_s, self.steps
        fuel, resid, short, loss = (self.sums[:, j].tolist() for j in range(4))
        peak, soc_end = self.peak.tolist(), self.soc_end.tolist()
        bits = tuple(enumerate(_k.CLAMP_BITS, start=_CNT_BIT))
        out = []
        distances = np.broadcast_to(np.asarray(distance_km, dtype=np.float64), (self.n,)).tolist()
        for i, c in enumerate(self.counts.tolist()):
            fuel_g, soc_i, soc_e = fuel[i], soc0[i], soc_end[i]  # fuel_g: the map's fuel (the env's info["fuel_g"])
            distance_km = distances[i]
            corr = corrected_fuel_g(fuel_g, soc_i, soc_e, vehicle, eta)
            starts = c[_CNT_STARTS]
            start_fuel_g = float(starts * vehicle.engine.start_fuel_g)  # one charge per start (docs/model.md)
            total_g = fuel_g + start_fuel_g
            corr_total = corrected_fuel_g(total_g, soc_i, soc_e, vehicle, eta)
            s = {
                "fuel_g": fuel_g,
                "distance_km": float(distance_km),
                "fuel_l_per_100km": fuel_l_per_100km(fuel_g, distance_km, vehicle),
                "fuel_corrected_g": corr,
                "fuel_corrected_l_per_100km": fuel_l_per_100km(corr, distance_km, vehicle),
                "soc_initial": soc_i,
                "soc_end": soc_e,
                "soc_error_pct": soc_error_pct(soc_i, soc_e),
                "energy_residual_j": resid[i] * dt_s,
                "energy_residual_max_w": peak[i],
                "clamp_count": c[_CNT_CLAMP],
                "intervention_steps": c[_CNT_INTERVENTION],
                "adjustment_steps": c[_CNT_ADJUSTMENT],
                "map_range_count": c[_CNT_MAP],
                "over_speed_steps": c[_CNT_OVERSPEED],
                "shortfall_steps": c[_CNT_SHORTFALL],
                "shortfall_energy_j": short[i],
                "engine_starts": starts,
                "engine_starts_per_km": float(starts / distance_km) if distance_km > 0 else float("nan"),
                "engine_start_fuel_g": start_fuel_g,
                # With the engine starts' fuel: what the controllers are ranked on (docs/metrics.md).
                "fuel_total_g": total_g,
                "fuel_total_l_per_100km": fuel_l_per_100km(total_g, distance_km, vehicle),
                "fuel_total_corrected_g": corr_total,
                "fuel_total_corrected_l_per_100km": fuel_l_per_100km(corr_total, distance_km, vehicle),
                "mode_share_ev": c[_CNT_MODE + _k.MODE_EV] / steps,  # = np.mean(mode == EV): count / T
                "mode_share_series": c[_CNT_MODE + _k.MODE_SERIES] / steps,
                "mode_share_parallel": c[_CNT_MODE + _k.MODE_PARALLEL] / steps,
                "loss_total_j": loss[i],
                "charge_equivalent_efficiency": float(eta),
            }
            for col, bit_name in bits:
                s[f"clamp_{bit_name}"] = c[col]
            out.append(s)
        return out


def summarize(trace: Mapping[str, np.ndarray], initial_soc: np.ndarray, distance_km: float, vehicle: Vehicle,
              dt_s: float) -> list[dict[str, float]]:
    """Summaries per vehicle from a trace of (T, N) arrays ((T,) for one vehicle); docs/metrics.md.

    The same :class:`SummaryAccumulator` as :func:`simulate` uses, fed the trace step by step.
    """
    n = np.size(initial_soc)
    acc = SummaryAccumulator(n, dt_s)
    acc.add(trace)
    return acc.summaries(initial_soc, distance_km, vehicle)


# Trace names besides the kernel's FIELDS: the commands as given, and the SoC before each step.
_EXTRA_TRACES = ("u_mg1", "u_mg2", "soc_start")


def _recorded_names(record) -> tuple[str, ...]:
    """The trace names that ``record`` asks for (see :func:`simulate`); a ValueError lists the choices."""
    valid = _k.FIELDS + _EXTRA_TRACES
    choices = ("record must be 'all', 'summary' or a sequence of names from phev_marl.sim.FIELDS and "
               f"{', '.join(map(repr, _EXTRA_TRACES))}")
    if isinstance(record, str):
        if record == "all":
            return valid
        if record == "summary":
            return ()
        raise ValueError(f"{choices}; got {record!r}.")
    if not isinstance(record, Sequence):
        raise ValueError(f"{choices}; got a {type(record).__name__}.")
    bad = [name for name in record if name not in valid]
    if bad:
        raise ValueError(f"{choices}; got unknown names {bad}. Valid names: {', '.join(valid)}.")
    return tuple(dict.fromkeys(record))  # without repeats, in the order given


STANDARD_AMBIENT_C: float = 25.0
"""The ambient of a drive with an engine temperature, deg C, unless told otherwise: the middle of the
FTP test cell's 20-30 deg C (68-86 deg F, 40 CFR 86.130), where the engine soaks before a cold start."""


def simulate(controller: Controller, cycle, initial_soc, vehicle: Vehicle | None = None,
             simulator: Simulator | None = None, record: str | Sequence[str] = "all",
             initial_engine_temp_c=None, ambient_temp_c: float | None = None) -> SimResult:
    """Drive ``cycle`` with ``controller`` from ``initial_soc`` (a float, or an array of N vehicles).

    Args:
        controller: callable ``(ControllerInput) -> (u_mg1, u_mg2)``, arrays of shape (N,).
        cycle: a :class:`~phev_marl.cycles.DriveCycle`, a shipped cycle name or a CSV path; or a list
            of N of them, one per vehicle, of the same number of steps (a batch of drives in one loop,
            e.g. phase orders of the learning cycle: each vehicle drives as it would alone). The
            controller's ``reset`` then receives the list of ``DriveCycle``; the result's
            ``cycle_name`` and ``distance_km`` are tuples, one per vehicle.
        initial_soc: float (one vehicle; the summary is a dict) or array of N values (a list of dicts).
        vehicle: the vehicle; the reference car if None (ignored when ``simulator`` is given).
        simulator: reuse a built :class:`Simulator` (avoids rebuilding the kernel parameters).
        record: what the trace keeps. ``"all"``: every kernel field and ``u_mg1``, ``u_mg2``,
            ``soc_start`` (41 + 3 floats a vehicle-step: 1.8 GiB for 4096 vehicles on UDDS).
            ``"summary"``: nothing (an empty ``trace``), only the summaries, accumulated every step
            (several times faster: docs/model.md, "Performance"). A sequence of those names: only
            those. The summaries are the same floats, bit for bit, whatever is recorded.
        initial_engine_temp_c: the engine temperature at the start [deg C], a float or one per vehicle;
            the engine then warms and cools step by step (``eng_temp_c``; docs/model.md, "Engine
            temperature"), and a cold engine burns extra friction fuel (``fuel_cold_g_per_s``, part of
            the fuel). None (the default): the warm engine, held at its operating temperature, which
            is the model without a thermal state, bit for bit.
        ambient_temp_c: the ambient the engine cools to [deg C], only with ``initial_engine_temp_c``;
            :data:`STANDARD_AMBIENT_C` if None.
    """
    names = _recorded_names(record)
    batch = _cycle_batch(cycle)
    cyc = batch[0] if batch is not None else _cycles.load(cycle)
    sim = simulator if simulator is not None else Simulator(vehicle)
    veh = sim.vehicle
    if abs(cyc.dt_s - veh.dt_s) > 1e-12:
        raise ValueError(f"cycle step {cyc.dt_s} s differs from the vehicle's dt_s {veh.dt_s} s.")
    single = np.ndim(initial_soc) == 0
    soc0 = np.atleast_1d(np.asarray(initial_soc, dtype=np.float64)).copy()
    if soc0.ndim != 1 or soc0.size == 0:
        raise ValueError(f"initial_soc must be a float or a 1-D array, got shape {np.shape(initial_soc)}.")
    veh.battery.check_soc("initial_soc", soc0)
    n = soc0.size
    steps = cyc.n_steps
    eng_temp, ambient = _thermal_state(initial_engine_temp_c, ambient_temp_c, n)
    if batch is not None:
        if single or len(batch) != n:
            raise ValueError(f"cycle is a list of {len(batch)} cycles, one per vehicle, but initial_soc has "
                             f"{1 if single else n} value(s); pass one initial SoC per cycle.")
        # (steps, N): each vehicle's own speeds and demand (the kernel takes per-vehicle speeds)
        speed_kn = np.ascontiguousarray(np.stack([c.step_speed_mps for c in batch], axis=1))
        accel_kn = np.ascontiguousarray(np.stack([c.accel_mps2 for c in batch], axis=1))
        t_dem, p_dem = (x.reshape(steps, n) for x in sim.wheel_demand(speed_kn.ravel(), accel_kn.ravel()))
    else:
        t_dem, p_dem = sim.wheel_demand(cyc.step_speed_mps, cyc.accel_mps2)
    # Everything the loop touches is built here: it allocates no array data.
    every_field = names[:_k.N_FIELDS] == _k.FIELDS
    if every_field:  # the output buffer's memory order: one plain copy per step
        trace_buf = np.empty((steps, n, _k.N_FIELDS))
        logs = {name: trace_buf[:, :, j] for j, name in enumerate(_k.FIELDS)}
    else:
        logs = {name: np.empty((steps, n)) for name in names if name in _k.FIELD_INDEX}
    copied = [(logs[name], _k.FIELD_INDEX[name]) for name in logs] if not every_field else []
    for name in _EXTRA_TRACES:
        if name in names:
            logs[name] = np.empty((steps, n))
    u1_log, u2_log, soc_log = (logs.get(name) for name in _EXTRA_TRACES)
    u1_now, u2_now = np.empty(n), np.empty(n)
    soc = soc0.copy()
    out = StepOutput(n)
    acc = SummaryAccumulator(n, veh.dt_s)
    time_s = cyc.time_s.tolist()
    if batch is None:  # one cycle: scalars per step, broadcast to the vehicles
        speed, accel = cyc.step_speed_mps.tolist(), cyc.accel_mps2.tolist()
        t_dem_l, p_dem_l = t_dem.tolist(), p_dem.tolist()
        v_k, a_k = np.empty(1), np.empty(1)
        fill = np.ndarray.fill
    else:  # one cycle per vehicle: rows (N,) per step
        speed, accel, t_dem_l, p_dem_l = list(speed_kn), list(accel_kn), list(t_dem), list(p_dem)
        v_k, a_k = np.empty(n), np.empty(n)
        fill = np.copyto
    obs = ControllerInput(0, 0.0, np.empty(n), np.empty(n), np.empty(n), np.empty(n), soc, 0.0, veh)
    if hasattr(controller, "reset"):
        controller.reset(n, batch if batch is not None else cyc, veh)
    for k in range(steps):
        obs.step = k
        obs.time_s = time_s[k]
        obs.progress = k / steps
        fill(obs.t_dem_nm, t_dem_l[k])
        fill(obs.p_dem_w, p_dem_l[k])
        fill(obs.speed_mps, speed[k])
        fill(obs.accel_mps2, accel[k])
        u1, u2 = controller(obs)
        u1 = _command_into(u1_now if u1_log is None else u1_log[k], u1, "u_mg1", controller, k, obs.time_s)
        u2 = _command_into(u2_now if u2_log is None else u2_log[k], u2, "u_mg2", controller, k, obs.time_s)
        if soc_log is not None:
            soc_log[k] = soc
        fill(v_k, speed[k])
        fill(a_k, accel[k])
        sim.step(v_k, a_k, u1, u2, soc, out, False, eng_temp, ambient)
        if every_field:
            trace_buf[k] = out.buffer.T
        else:
            for log, j in copied:
                log[k] = out.buffer[j]
        acc.add_step(out.buffer)
        soc[:] = out.buffer[_k.F_SOC]
        if eng_temp is not None:
            eng_temp[:] = out.buffer[_k.F_ENG_TEMP_C]
        obs.last = out
    distance = cyc.distance_km if batch is None else np.array([c.distance_km for c in batch])
    summary = acc.summaries(soc0, distance, veh)
    trace = {name: logs[name] for name in names}
    if single:
        trace = {key: val[:, 0] for key, val in trace.items()}
    if batch is not None:
        return SimResult(trace, summary, np.asarray(cyc.time_s[:-1]), tuple(c.name for c in batch),
                         tuple(c.distance_km for c in batch), n, False)
    return SimResult(trace, summary[0] if single else summary, np.asarray(cyc.time_s[:-1]), cyc.name,
                     cyc.distance_km, n, single)


def _thermal_state(initial_engine_temp_c, ambient_temp_c, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The engine temperatures (N,) the drive starts from and the ambient (1,), or (None, None) for the
    warm engine; a ValueError names a bad value."""
    if initial_engine_temp_c is None:
        if ambient_temp_c is not None:
            raise ValueError("ambient_temp_c needs initial_engine_temp_c: the warm engine (the default) is held at "
                             "its operating temperature whatever the ambient. Pass initial_engine_temp_c too.")
        return None, None
    temp = np.atleast_1d(np.asarray(initial_engine_temp_c, dtype=np.float64))
    if temp.ndim != 1 or temp.size not in (1, n):
        raise ValueError(f"initial_engine_temp_c must be a float or one value per vehicle ({n}), got shape "
                         f"{np.shape(initial_engine_temp_c)}.")
    amb = STANDARD_AMBIENT_C if ambient_temp_c is None else ambient_temp_c
    ambient = np.atleast_1d(np.asarray(amb, dtype=np.float64))
    if ambient.shape != (1,):
        raise ValueError(f"ambient_temp_c must be one temperature in deg C, got {amb!r}.")
    for name, arr in (("initial_engine_temp_c", temp), ("ambient_temp_c", ambient)):
        if not np.all(np.isfinite(arr)) or np.any(arr < -273.15):
            raise ValueError(f"{name} must be a finite temperature in deg C above -273.15, got {arr[:3]}.")
    return np.ascontiguousarray(np.broadcast_to(temp, (n,))).copy(), ambient


def _cycle_batch(cycle: Any) -> list[Any] | None:
    """The cycles of a per-vehicle list (loaded; equal steps and time axes), or None for one cycle."""
    if not isinstance(cycle, (list, tuple)):
        return None
    if not cycle:
        raise ValueError("cycle is an empty list; pass a cycle, or one cycle per vehicle.")
    batch = [_cycles.load(c) for c in cycle]
    first = batch[0]
    for i, c in enumerate(batch[1:], start=1):
        if c.n_steps != first.n_steps or not np.array_equal(c.time_s, first.time_s):
            raise ValueError(f"cycle[{i}] ({c.name!r}, {c.n_steps} steps) and cycle[0] ({first.name!r}, "
                             f"{first.n_steps} steps) have different time axes; a batch of drives needs cycles of "
                             "the same length and time steps.")
    return batch


def _command_into(dst: np.ndarray, u, name: str, controller, k: int, time_s: float) -> np.ndarray:
    """Copy a controller's command (shape (N,), (1,) or scalar) into ``dst`` and check it is finite."""
    u = np.asarray(u, dtype=np.float64)
    if u.ndim > 1 or u.size not in (1, dst.size):
        raise ValueError(f"controller {controller!r} returned {name} of shape {u.shape} at step {k}; "
                         f"expected ({dst.size},) (one command per vehicle) or a scalar.")
    np.copyto(dst, u)
    if not _k.all_finite(dst):
        raise ValueError(f"controller {controller!r} returned NaN or inf at step {k} (t = {time_s} s).")
    return dst
