"""Driving cycles: loading, validation, slicing and the paper's learning cycle.

A :class:`DriveCycle` is a 1 Hz speed trace in SI units (s, m/s) with read-only arrays. The
shipped cycles live in ``envs/cycles/`` (installed as the data package ``phev_marl.envdata``);
their sources, licences and processing are described in ``envs/README.md`` and their figures in
``docs/cycles.md``. The data folder is found by :func:`phev_marl._data.data_root` (the
installed package ``phev_marl.envdata``, else ``<repo>/envs``). User cycles are CSV files with a
``time_s`` column and a ``speed_kmh`` or ``speed_mps`` column.

This module depends on numpy and the standard library only.

Example:
    >>> from phev_marl import cycles
    >>> udds = cycles.load("udds")
    >>> udds.n_steps, round(udds.distance_km, 3)
    (1369, 11.99)
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from phev_marl._data import data_root

__all__ = [
    "DriveCycle",
    "LEARNING_NAMES",
    "LEARNING_PHASES",
    "KMH_PER_MPS",
    "MAX_ACCEL_MPS2",
    "MAX_SPEED_KMH",
    "available",
    "concatenate",
    "learning_cycle",
    "learning_cycle_fixed",
    "learning_cycle_for_order",
    "load",
]

KMH_PER_MPS: float = 3.6
"""km/h per m/s (exact)."""

_DT_S: float = 1.0

MAX_SPEED_KMH: float = 250.0
"""Highest speed a cycle file may hold, km/h (the reference car tops out at 180 km/h; the fastest
regulatory cycles reach 131 km/h). ``load(path, max_speed_kmh=...)`` raises it explicitly."""

MAX_ACCEL_MPS2: float = 6.0
MAX_DURATION_S: float = 1e6
"""The longest cycle a file may describe, s (11.6 days at 1 Hz: a million steps); a longer one is almost
surely a wrong time column (ms, a Unix time stamp), and resampling it to 1 s would fill the memory."""
"""Largest acceleration or deceleration between two 1 Hz samples of a cycle file, m/s^2 (US06, the
harshest regulatory cycle, reaches 3.8 m/s^2; 6 m/s^2 is about the grip limit of a road car).
``load(path, max_accel_mps2=...)`` raises it explicitly."""
"""The only time step the simulator runs at, s."""

_STEP_TOL_S: float = 1e-6
"""Tolerance when checking that time steps are 1 s, s."""

_JOIN_TOL_MPS: float = 0.01
"""Largest speed jump allowed where two cycles are joined, m/s."""

# Canonical name -> file name in envs/cycles/.
_SHIPPED: dict[str, str] = {
    "udds": "udds.csv",
    "hwfet": "hwfet.csv",
    "us06": "us06.csv",
    "wltc": "wltc_class3b.csv",
    "nedc": "nedc.csv",
    "artemis_urban": "artemis_urban.csv",
    "artemis_rural": "artemis_rural.csv",
}
_ALIASES: dict[str, str] = {"wltc_class3b": "wltc", "wltp": "wltc"}

LEARNING_NAMES: tuple[str, ...] = ("learning", "learning_fixed")
"""Names :func:`load` resolves to :func:`learning_cycle_fixed`."""

LEARNING_PHASES: dict[str, tuple[str, int, int]] = {
    # Phase 1: the low-speed start of Artemis Rural: idle, then the two urban-like micro-trips
    # (<= 71 km/h) before the rural section; ends at the first 0 km/h sample of the stop at 154 s.
    "low_speed": ("artemis_rural", 0, 154),
    # Phase 2: RTS95 is not public, so US06's maximum-acceleration micro-trip stands in: the
    # launch at 48-49 s reaches 3.76 m/s^2, the largest in US06. Starts at the first 0 km/h
    # sample of the stop at 41-48 s and ends at the first 0 km/h sample of the stop at 128 s.
    "max_acceleration": ("us06", 41, 128),
    # Phase 3: the medium-speed part of UDDS after its 91 km/h "hill": seven micro-trips up to
    # 58.7 km/h, from the first 0 km/h sample of the stop at 333 s to the standstill at 766 s.
    "medium_speed": ("udds", 333, 766),
    # Phase 4: WLTC class 3b phase "High" exactly as GTR 15 bounds it; 0 km/h at both ends.
    "high_speed": ("wltc", 1023, 1477),
}
"""The four phases of the learning cycle, in the paper's order 1-4.

Phase name -> (shipped cycle, start_s, end_s), both ends inclusive, each a 0 km/h sample.
"""


@dataclass(frozen=True, eq=False, repr=False)
class DriveCycle:
    """A 1 Hz drive cycle in SI units with read-only arrays.

    The simulator drives step ``k`` (from ``time_s[k]`` to ``time_s[k + 1]``) at
    ``step_speed_mps[k]``, the mean of the two samples, with acceleration ``accel_mps2[k]``; the
    distance is therefore the trapezoid of the samples.

    Attributes:
        name: Cycle name, e.g. ``"udds"`` or ``"udds[0:300]"``.
        time_s: Sample times, s, shape ``(n,)``, steps of exactly ``dt_s``.
        speed_mps: Sample speeds, m/s, shape ``(n,)``, finite and >= 0.
        dt_s: Time step, s. Must be 1.0 (the simulator runs at 1 Hz); ``load`` resamples CSVs
            with other steps.

    Raises:
        ValueError: If an array is not 1-D, the lengths differ, there are fewer than 2 samples,
            a value is not finite, a speed is negative, or the time steps are not ``dt_s`` = 1 s.
            The message names the field.

    Example:
        >>> import numpy as np
        >>> c = DriveCycle("ramp", np.arange(3.0), np.array([0.0, 1.0, 2.0]))
        >>> c.n_steps, c.step_speed_mps.tolist(), c.accel_mps2.tolist()
        (2, [0.5, 1.5], [1.0, 1.0])
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    dt_s: float = _DT_S

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"DriveCycle.name must be a non-empty str, got {self.name!r}.")
        time_s = _frozen_float_array(self.time_s, "time_s")
        speed_mps = _frozen_float_array(self.speed_mps, "speed_mps")
        if time_s.shape != speed_mps.shape:
            raise ValueError(
                f"DriveCycle {self.name!r}: time_s and speed_mps must have the same length, got "
                f"{time_s.shape[0]} and {speed_mps.shape[0]}."
            )
        if time_s.shape[0] < 2:
            raise ValueError(
                f"DriveCycle {self.name!r}: time_s needs at least 2 samples (one step), got "
                f"{time_s.shape[0]}."
            )
        if not np.all(np.isfinite(time_s)):
            k = int(np.flatnonzero(~np.isfinite(time_s))[0])
            raise ValueError(f"DriveCycle {self.name!r}: time_s[{k}] = {time_s[k]} is not finite.")
        if not np.all(np.isfinite(speed_mps)):
            k = int(np.flatnonzero(~np.isfinite(speed_mps))[0])
            raise ValueError(
                f"DriveCycle {self.name!r}: speed_mps[{k}] = {speed_mps[k]} is not finite."
            )
        if np.any(speed_mps < 0.0):
            k = int(np.flatnonzero(speed_mps < 0.0)[0])
            raise ValueError(
                f"DriveCycle {self.name!r}: speed_mps[{k}] = {speed_mps[k]} is negative; speeds "
                "must be >= 0 (reverse driving is not modelled)."
            )
        dt_s = float(self.dt_s)
        if dt_s != _DT_S:
            raise ValueError(
                f"DriveCycle {self.name!r}: dt_s must be {_DT_S} s (the simulator runs at 1 Hz), "
                f"got {self.dt_s!r}; load the cycle with phev_marl.cycles.load() to resample it."
            )
        steps = np.diff(time_s)
        bad = np.abs(steps - dt_s) > _STEP_TOL_S
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"DriveCycle {self.name!r}: time_s must advance in steps of dt_s = {dt_s} s, but "
                f"time_s[{k + 1}] - time_s[{k}] = {steps[k]:g} s; load the cycle with "
                "phev_marl.cycles.load() to resample it."
            )
        step_speed = 0.5 * (speed_mps[:-1] + speed_mps[1:])
        accel = np.diff(speed_mps) / dt_s
        step_speed.setflags(write=False)
        accel.setflags(write=False)
        object.__setattr__(self, "time_s", time_s)
        object.__setattr__(self, "speed_mps", speed_mps)
        object.__setattr__(self, "dt_s", dt_s)
        # Built once here so the simulator's step never allocates.
        object.__setattr__(self, "_step_speed_mps", step_speed)
        object.__setattr__(self, "_accel_mps2", accel)

    # -- derived quantities ------------------------------------------------------------------

    @property
    def n_steps(self) -> int:
        """Number of simulation steps, ``n - 1``."""
        return self.time_s.shape[0] - 1

    @property
    def step_speed_mps(self) -> np.ndarray:
        """Speed driven during each step, m/s, shape ``(n - 1,)``: ``(v[k] + v[k+1]) / 2``."""
        return self._step_speed_mps  # type: ignore[attr-defined,no-any-return]

    @property
    def accel_mps2(self) -> np.ndarray:
        """Acceleration during each step, m/s², shape ``(n - 1,)``: ``(v[k+1] - v[k]) / dt_s``."""
        return self._accel_mps2  # type: ignore[attr-defined,no-any-return]

    @property
    def distance_km(self) -> float:
        """Distance, km: the trapezoid of the samples, ``sum(step_speed_mps * dt_s) / 1000``."""
        return float(np.sum(self.step_speed_mps) * self.dt_s / 1000.0)

    @property
    def duration_s(self) -> float:
        """Duration, s: ``time_s[-1] - time_s[0]``."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def max_speed_kmh(self) -> float:
        """Largest sample speed, km/h."""
        return float(np.max(self.speed_mps) * KMH_PER_MPS)

    @property
    def mean_speed_kmh(self) -> float:
        """Mean speed including stops, km/h: distance over duration."""
        return self.distance_km * 1000.0 / self.duration_s * KMH_PER_MPS

    # -- operations --------------------------------------------------------------------------

    def segment(self, start_s: float, end_s: float) -> DriveCycle:
        """The samples with ``start_s <= time_s <= end_s``, time re-based to 0.

        Args:
            start_s: First time to keep, s (same clock as ``time_s``).
            end_s: Last time to keep, s, inclusive.

        Returns:
            A new cycle named like ``"udds[0:300]"``.

        Raises:
            ValueError: If fewer than 2 samples fall inside ``[start_s, end_s]``.

        Example:
            >>> seg = load("udds").segment(0, 300)
            >>> seg.name, seg.duration_s
            ('udds[0:300]', 300.0)
        """
        keep = (self.time_s >= start_s - _STEP_TOL_S) & (self.time_s <= end_s + _STEP_TOL_S)
        name = f"{self.name}[{start_s:g}:{end_s:g}]"
        if np.count_nonzero(keep) < 2:
            raise ValueError(
                f"segment {name}: fewer than 2 samples of {self.name!r} lie in "
                f"[{start_s:g}, {end_s:g}] s; the cycle spans [{self.time_s[0]:g}, "
                f"{self.time_s[-1]:g}] s. Pick start_s < end_s inside that range."
            )
        t = self.time_s[keep]
        return DriveCycle(name, t - t[0], self.speed_mps[keep], self.dt_s)

    # -- dunder helpers ----------------------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DriveCycle):
            return NotImplemented
        return (
            self.name == other.name
            and self.dt_s == other.dt_s
            and np.array_equal(self.time_s, other.time_s)
            and np.array_equal(self.speed_mps, other.speed_mps)
        )

    __hash__ = None  # type: ignore[assignment]  # arrays are not hashable

    def __repr__(self) -> str:
        return (
            f"DriveCycle(name={self.name!r}, n_steps={self.n_steps}, "
            f"duration_s={self.duration_s:g}, distance_km={self.distance_km:.3f}, "
            f"max_speed_kmh={self.max_speed_kmh:.2f})"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through the constructor so unpickled arrays are validated and read-only again.
        return (DriveCycle, (self.name, self.time_s, self.speed_mps, self.dt_s))


def _frozen_float_array(value: Any, field: str) -> np.ndarray:
    """A read-only float64 copy of ``value``; ValueError naming ``field`` if not 1-D numeric."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"DriveCycle.{field} must be a 1-D array of numbers: {exc}") from exc
    if arr.ndim != 1:
        raise ValueError(f"DriveCycle.{field} must be 1-D, got shape {arr.shape}.")
    arr.setflags(write=False)
    return arr


# -- joining -------------------------------------------------------------------------------------


def concatenate(cycles: Sequence[DriveCycle], name: str) -> DriveCycle:
    """Join cycles end to end into one.

    Each cycle's last sample and the next cycle's first sample are the same instant: when their
    speeds agree within 0.01 m/s (e.g. both 0 km/h) the shared sample is kept once, from the
    earlier cycle, so joining ``c.segment(0, t)`` and ``c.segment(t, end)`` gives back ``c``. A
    larger jump is a discontinuity in speed and raises.

    Args:
        cycles: One or more cycles, in driving order.
        name: Name of the joined cycle.

    Returns:
        The joined cycle, time starting at 0, with ``sum(c.n_steps)`` steps.

    Raises:
        ValueError: If ``cycles`` is empty or a join jumps by more than 0.01 m/s.

    Example:
        >>> udds = load("udds")
        >>> joined = concatenate([udds.segment(0, 333), udds.segment(333, 1369)], "udds")
        >>> joined == udds
        True
    """
    cycles = list(cycles)
    if not cycles:
        raise ValueError("concatenate() needs at least one DriveCycle, got none.")
    for i, c in enumerate(cycles):
        if not isinstance(c, DriveCycle):
            raise ValueError(f"concatenate(): cycles[{i}] is {type(c).__name__}, not DriveCycle.")
    speeds = [cycles[0].speed_mps]
    for prev, nxt in zip(cycles[:-1], cycles[1:], strict=True):
        jump = float(nxt.speed_mps[0] - prev.speed_mps[-1])
        if abs(jump) > _JOIN_TOL_MPS:
            raise ValueError(
                f"concatenate({name!r}): {prev.name!r} ends at {prev.speed_mps[-1]:.3f} m/s but "
                f"{nxt.name!r} starts at {nxt.speed_mps[0]:.3f} m/s (jump {jump:+.3f} m/s > "
                f"{_JOIN_TOL_MPS} m/s). Join cycles at equal speeds, e.g. at standstills."
            )
        speeds.append(nxt.speed_mps[1:])
    speed = np.concatenate(speeds)
    return DriveCycle(name, np.arange(speed.shape[0], dtype=np.float64) * _DT_S, speed, _DT_S)


# -- shipped cycles ------------------------------------------------------------------------------


def available() -> list[str]:
    """Names of the shipped cycles (aliases ``wltc_class3b`` and ``wltp`` also load ``wltc``).

    Returns:
        The canonical names, in a fixed order.

    Example:
        >>> available()
        ['udds', 'hwfet', 'us06', 'wltc', 'nedc', 'artemis_urban', 'artemis_rural']
    """
    return list(_SHIPPED)


def _canonical(name: str) -> str | None:
    key = name.strip().lower()
    key = _ALIASES.get(key, key)
    return key if key in _SHIPPED else None


@lru_cache(maxsize=None)
def _load_shipped(canonical: str) -> DriveCycle:
    # Safe to cache: DriveCycle is frozen and its arrays are read-only.
    resource = data_root() / "cycles" / _SHIPPED[canonical]
    return _parse_csv(resource.read_text(encoding="utf-8"), str(resource), canonical)


def load(name_or_path: str | Path | DriveCycle, *, max_speed_kmh: float = MAX_SPEED_KMH,
         max_accel_mps2: float = MAX_ACCEL_MPS2) -> DriveCycle:
    """Load a shipped cycle by name, or a user cycle from a CSV file.

    A user CSV has one header row naming a ``time_s`` column and a ``speed_kmh`` or
    ``speed_mps`` column (``speed_mps`` wins if both are present); other columns and blank lines
    are ignored. Time must be strictly increasing. Steps of exactly 1 s are kept as they are;
    any other increasing time axis (a constant step that is not 1 s, or irregular steps) is
    resampled to 1 s by linear interpolation from the first time stamp up to the last whole
    second, with a ``UserWarning``.

    Args:
        max_speed_kmh, max_accel_mps2: plausibility limits of a CSV file (:data:`MAX_SPEED_KMH`,
            :data:`MAX_ACCEL_MPS2`); a file beyond them is an error naming the line. Raise them
            explicitly for an unusual cycle.
        name_or_path: A shipped name (case-insensitive, see :func:`available`), ``"learning"`` or
            ``"learning_fixed"`` (the learning cycle with its phases in the paper's order: ``load``
            is deterministic; the reshuffled one is :func:`learning_cycle`), a learning cycle with a
            given phase order such as ``"learning[2,0,3,1]"`` (the names the cycles carry), a path to a CSV file
            (``str`` or ``Path``), or a ``DriveCycle`` (returned as is).

    Returns:
        The cycle in SI units at 1 Hz. A user cycle is named after the file stem.

    Raises:
        ValueError: For an unknown name (the message lists the shipped names), a missing or
            empty file, missing columns, a row with more fields than the header, a non-numeric,
            NaN/inf or negative value, a time that does not increase, a speed or acceleration
            beyond the limits, or a cycle that covers no distance. Messages name the file and the
            1-based line.

    Example:
        >>> load("WLTP").name
        'wltc'
    """
    if isinstance(name_or_path, DriveCycle):
        return name_or_path
    if isinstance(name_or_path, str):
        if name_or_path.strip().lower() in LEARNING_NAMES:
            return learning_cycle_fixed()
        order = _learning_order(name_or_path)
        if order is not None:
            return learning_cycle_for_order(order)
        canonical = _canonical(name_or_path)
        if canonical is not None:
            return _load_shipped(canonical)
        looks_like_path = (
            name_or_path.lower().endswith(".csv")
            or "/" in name_or_path
            or "\\" in name_or_path
            or Path(name_or_path).exists()
        )
        if not looks_like_path:
            raise ValueError(
                f"Unknown drive cycle {name_or_path!r}. Shipped cycles: {available()} (also "
                "'wltc_class3b' and 'wltp' for 'wltc'); or pass a path to a CSV file with "
                "columns time_s and speed_kmh or speed_mps."
            )
        path = Path(name_or_path)
    elif isinstance(name_or_path, Path):
        path = name_or_path
    else:
        raise ValueError(
            f"load() expects a cycle name, a path or a DriveCycle, got "
            f"{type(name_or_path).__name__}."
        )
    if not path.is_file():
        raise ValueError(
            f"Drive cycle file '{path}' not found (or not a file). Check the path, or use a "
            f"shipped cycle name: {available()}."
        )
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"Drive cycle file '{path}' could not be read as UTF-8 text ({exc}); save it as a "
            "plain UTF-8 CSV."
        ) from exc
    return _parse_csv(text, str(path), path.stem, max_speed_kmh=max_speed_kmh, max_accel_mps2=max_accel_mps2)


def _parse_csv(text: str, source: str, name: str, *, max_speed_kmh: float = MAX_SPEED_KMH,
               max_accel_mps2: float = MAX_ACCEL_MPS2) -> DriveCycle:
    """Parse ``time_s`` + ``speed_kmh``/``speed_mps`` CSV text; errors name ``source`` and line."""
    fix_header = "The first line must be a header such as 'time_s,speed_kmh' or 'time_s,speed_mps'."
    rows = csv.reader(text.splitlines())
    header: list[str] | None = None
    header_line = 0
    for line_no, row in enumerate(rows, start=1):
        if any(cell.strip() for cell in row):
            header, header_line = [cell.strip() for cell in row], line_no
            break
    if header is None:
        raise ValueError(f"{source}: the file is empty. {fix_header}")
    if "time_s" not in header:
        raise ValueError(
            f"{source}, line {header_line}: no 'time_s' column; columns found: {header}. "
            f"{fix_header}"
        )
    if "speed_mps" in header:
        speed_col, to_mps = "speed_mps", 1.0
    elif "speed_kmh" in header:
        speed_col, to_mps = "speed_kmh", 1.0 / KMH_PER_MPS
    else:
        raise ValueError(
            f"{source}, line {header_line}: no speed column ('speed_kmh' or 'speed_mps'); "
            f"columns found: {header}. {fix_header}"
        )
    i_t, i_v = header.index("time_s"), header.index(speed_col)

    times: list[float] = []
    speeds: list[float] = []
    lines: list[int] = []
    for line_no, row in enumerate(rows, start=header_line + 1):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) > len(header):
            raise ValueError(
                f"{source}, line {line_no}: the row has {len(row)} fields but the header has {len(header)} "
                f"({header}); a decimal comma (e.g. '1,5' for 1.5) splits a number in two. Use '.' as the "
                "decimal point, or quote the field."
            )
        t = _cell(row, i_t, "time_s", source, line_no)
        v = _cell(row, i_v, speed_col, source, line_no)
        if v < 0.0:
            raise ValueError(
                f"{source}, line {line_no}: {speed_col} = {v:g} is negative; speeds must be "
                ">= 0. Fix or remove the row."
            )
        if v * to_mps * KMH_PER_MPS > max_speed_kmh:
            raise ValueError(
                f"{source}, line {line_no}: {speed_col} = {v:g} is {v * to_mps * KMH_PER_MPS:.1f} km/h, above the "
                f"limit of {max_speed_kmh:g} km/h (phev_marl.cycles.MAX_SPEED_KMH); check the unit of the column "
                "(speed_kmh or speed_mps), or raise it with load(path, max_speed_kmh=...)."
            )
        if times and t <= times[-1]:
            raise ValueError(
                f"{source}, line {line_no}: time_s = {t:g} does not increase (previous row, line "
                f"{lines[-1]}, has {times[-1]:g}); time must be strictly increasing. Sort the "
                "rows and remove duplicates."
            )
        if times and t - times[0] > MAX_DURATION_S:
            raise ValueError(
                f"{source}, line {line_no}: time_s = {t:g} is {t - times[0]:g} s after the first row (line "
                f"{lines[0]}), beyond the longest cycle of {MAX_DURATION_S:g} s (phev_marl.cycles.MAX_DURATION_S); "
                "the time column must be in seconds. Fix the row or the unit."
            )
        times.append(t)
        speeds.append(v * to_mps)
        lines.append(line_no)
    if len(times) < 2:
        where = f"line {header_line}: no data rows" if not times else (
            f"line {lines[0]}: only one data row"
        )
        raise ValueError(
            f"{source}, {where} after the header; a drive cycle needs at least 2 samples, 1 s "
            "apart. Add the missing rows."
        )

    time_s = np.asarray(times, dtype=np.float64)
    speed_mps = np.asarray(speeds, dtype=np.float64)
    steps = np.diff(time_s)
    if np.any(np.abs(steps - _DT_S) > _STEP_TOL_S):
        time_s, speed_mps = _resample_1hz(time_s, speed_mps, steps, source)
    accel = np.diff(speed_mps) / _DT_S
    if accel.size and np.max(np.abs(accel)) > max_accel_mps2:
        k = int(np.argmax(np.abs(accel)))
        near = lines[int(np.searchsorted(np.asarray(times), time_s[k + 1]).clip(0, len(lines) - 1))]
        raise ValueError(
            f"{source}, near line {near}: the speed changes by {accel[k]:+.2f} m/s^2 between t = {time_s[k]:g} s and "
            f"{time_s[k + 1]:g} s, beyond the limit of {max_accel_mps2:g} m/s^2 (phev_marl.cycles.MAX_ACCEL_MPS2); "
            "check the time and speed columns, or raise it with load(path, max_accel_mps2=...)."
        )
    cycle = DriveCycle(name, time_s, speed_mps, _DT_S)
    if not cycle.distance_km > 0.0:
        raise ValueError(
            f"{source}: the cycle covers no distance (every speed is 0), so no fuel per distance exists; give a "
            "cycle that moves."
        )
    return cycle


def _cell(row: list[str], index: int, column: str, source: str, line_no: int) -> float:
    """One finite float from ``row[index]``; ValueError naming the file, line and column."""
    if index >= len(row):
        raise ValueError(
            f"{source}, line {line_no}: the row has {len(row)} field(s), so column '{column}' "
            f"(field {index + 1}) is missing. Give every row a value for each header column."
        )
    raw = row[index].strip()
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(
            f"{source}, line {line_no}: {column} = {raw!r} is not a number. Use plain decimal "
            "numbers with a '.' decimal point."
        ) from None
    if not math.isfinite(value):
        raise ValueError(
            f"{source}, line {line_no}: {column} = {raw!r} is not finite (NaN or inf). Replace "
            "it with a measured value or remove the row."
        )
    return value


def _resample_1hz(
    time_s: np.ndarray, speed_mps: np.ndarray, steps: np.ndarray, source: str
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation onto ``t0, t0 + 1, ...`` up to the last whole second, with a warning."""
    n_new = int(math.floor((time_s[-1] - time_s[0]) / _DT_S + _STEP_TOL_S)) + 1
    if n_new < 2:
        raise ValueError(
            f"{source}: the cycle spans {time_s[-1] - time_s[0]:g} s, too short to resample to "
            "1 s steps (at least 2 samples, 1 s apart, are needed)."
        )
    new_t = time_s[0] + np.arange(n_new, dtype=np.float64) * _DT_S
    new_v = np.interp(new_t, time_s, speed_mps)
    if np.allclose(steps, steps[0], rtol=0.0, atol=_STEP_TOL_S):
        how = f"a constant step of {steps[0]:g} s"
    else:
        how = f"irregular steps ({steps.min():g} to {steps.max():g} s)"
    warnings.warn(
        f"{source}: time_s has {how}, not 1 s; resampled to 1 s by linear interpolation "
        f"({time_s.shape[0]} -> {n_new} samples). Provide 1 Hz data to avoid this.",
        UserWarning,
        stacklevel=4,
    )
    return new_t, new_v


# -- learning cycle ------------------------------------------------------------------------------


def _phases() -> list[DriveCycle]:
    return [load(cyc).segment(start, end) for cyc, start, end in LEARNING_PHASES.values()]


def _learning(order: Iterable[int]) -> DriveCycle:
    order = [int(i) for i in order]
    phases = _phases()
    return concatenate([phases[i] for i in order], f"learning[{','.join(map(str, order))}]")


def learning_cycle(rng: np.random.Generator) -> DriveCycle:
    """The paper's four-phase learning cycle, with the phases in a random order.

    Hua et al. (2023), Fig. 6, build the learning cycle from four phases: (1) the low-speed
    region of Artemis Rural, (2) the maximum acceleration of RTS95, (3) the medium-speed region
    of UDDS and (4) the high-speed region of WLTP, reshuffled every episode. RTS95 is not public,
    so phase 2 is US06's maximum-acceleration micro-trip instead. The boundaries are in
    :data:`LEARNING_PHASES`; every phase starts and ends at 0 km/h, so the joins are seamless.

    Args:
        rng: Source of the order, ``rng.permutation(4)``; the same generator state gives the same
            cycle.

    Returns:
        The joined cycle, named like ``"learning[2,0,3,1]"`` (0-based indices into
        ``LEARNING_PHASES``, in driving order).

    Raises:
        TypeError: If ``rng`` is not a ``numpy.random.Generator``.

    Example:
        >>> import numpy as np
        >>> c = learning_cycle(np.random.default_rng(0))
        >>> c.name.startswith("learning["), float(c.speed_mps[0]), float(c.speed_mps[-1])
        (True, 0.0, 0.0)
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"learning_cycle() needs a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}."
        )
    return _learning(rng.permutation(len(LEARNING_PHASES)))


def _learning_order(name: str) -> list[int] | None:
    """The phase order of a name like ``"learning[2,0,3,1]"``, or None for any other name."""
    text = name.strip().lower().replace(" ", "")
    if not (text.startswith("learning[") and text.endswith("]")):
        return None
    try:
        return [int(x) for x in text[len("learning["):-1].split(",")]
    except ValueError:
        raise ValueError(f"{name!r}: a learning cycle order is written like 'learning[2,0,3,1]' (a permutation "
                         f"of 0..{len(LEARNING_PHASES) - 1}).") from None


def learning_cycle_for_order(order: Sequence[int]) -> DriveCycle:
    """The learning cycle with its phases in ``order`` (a permutation of 0..3, indices into
    :data:`LEARNING_PHASES`); ``learning_cycle(rng)`` is this with ``order = rng.permutation(4)``.

    Example:
        >>> learning_cycle_for_order([3, 2, 1, 0]).name
        'learning[3,2,1,0]'
    """
    idx = [int(i) for i in order]
    if sorted(idx) != list(range(len(LEARNING_PHASES))):
        raise ValueError(f"order must be a permutation of 0..{len(LEARNING_PHASES) - 1}, got {list(order)!r}.")
    return _learning(idx)


def learning_cycle_fixed() -> DriveCycle:
    """The learning cycle with the phases in the paper's order 1, 2, 3, 4 (for evaluation).

    Returns:
        The joined cycle, named ``"learning[0,1,2,3]"``.

    Example:
        >>> learning_cycle_fixed().name
        'learning[0,1,2,3]'
    """
    return _learning(range(len(LEARNING_PHASES)))
