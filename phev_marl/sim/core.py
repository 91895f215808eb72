"""The Python face of the kernel: :class:`Simulator` and its preallocated :class:`StepOutput`."""

from __future__ import annotations

import numpy as np

from phev_marl.sim import kernel as _k
from phev_marl.sim.params import Vehicle
from phev_marl.sim.vehicle import load_vehicle


class StepOutput:
    """Per-step outputs for N vehicles; each field is a read-only view of shape (N,).

    Fields are listed in :data:`phev_marl.sim.kernel.FIELDS` (units in the names), e.g.
    ``out.fuel_rate_g_per_s``, ``out.soc``, ``out.mode``, ``out.clamp_flags``.

    Example:
        >>> from phev_marl.sim import Simulator
        >>> sim = Simulator()
        >>> out = sim.step(10.0, 0.5, [0.0], [1.0], [0.5])
        >>> int(out.mode[0])  # EV: MG2 covers the demand
        0
    """

    __slots__ = ("buffer", "n")

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.buffer = _k.output_buffer(self.n)  # (N_FIELDS, n), each vehicle's fields adjacent in memory

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            row = _k.FIELD_INDEX[name]
        except KeyError:
            raise AttributeError(f"StepOutput has no field {name!r}; fields: {', '.join(_k.FIELDS)}") from None
        view = self.buffer[row]
        view.flags.writeable = False
        return view

    def as_dict(self, i: int | None = None) -> dict[str, np.ndarray | float]:
        """All fields for all vehicles, or floats for vehicle ``i``."""
        if i is None:
            return {name: self.buffer[k].copy() for k, name in enumerate(_k.FIELDS)}
        return {name: float(self.buffer[k, i]) for k, name in enumerate(_k.FIELDS)}


def _as_array(name: str, value, n: int | None) -> np.ndarray:
    """A float64, C-contiguous 1-D view or copy of ``value``, of size 1 or ``n`` (values not checked)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == 1 and value.flags.c_contiguous:
        arr = value  # the common case, without conversions
    else:
        arr = np.ascontiguousarray(np.atleast_1d(np.asarray(value, dtype=np.float64)))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array of shape (N,), got shape {arr.shape}.")
    if n is not None and arr.size not in (1, n):
        raise ValueError(f"{name} has {arr.size} values, expected {n} (one per vehicle) or 1.")
    return arr


_INPUT_NAMES = ("speed_mps", "accel_mps2", "u_mg1", "u_mg2", "soc")


def _input_error(code: int, arrays: tuple[np.ndarray, ...], soc_min: float, soc_max: float) -> ValueError:
    """The message for the first problem :func:`~phev_marl.sim.kernel.check_step_inputs` found."""
    if code <= len(_INPUT_NAMES):
        arr = arrays[code - 1]
        return ValueError(f"{_INPUT_NAMES[code - 1]} contains NaN or inf: {arr[~np.isfinite(arr)][:3]}.")
    if code == _k.BAD_SPEED_NEGATIVE:
        v = arrays[0]
        return ValueError(f"speed_mps must be >= 0, got {v[v < 0][:3]}.")
    s = arrays[4]
    return ValueError(f"soc must lie in the window [{soc_min}, {soc_max}], got {s[(s < soc_min) | (s > soc_max)][:3]}.")


class Simulator:
    """Batched one-step simulator of a multi-mode PHEV; all controllers share it.

    Args:
        vehicle: a :class:`~phev_marl.sim.params.Vehicle`; the shipped reference car if None.

    Example:
        >>> from phev_marl.sim import Simulator
        >>> sim = Simulator()
        >>> out = sim.step(speed_mps=[20.0, 20.0], accel_mps2=[0.0, 0.0],
        ...                u_mg1=[0.0, 0.5], u_mg2=[1.0, 1.0], soc=[0.3, 0.3])
        >>> [int(m) for m in out.mode]  # EV, then series with MG1 generating
        [0, 1]
    """

    def __init__(self, vehicle: Vehicle | None = None) -> None:
        if vehicle is None:
            vehicle = load_vehicle()
        if not isinstance(vehicle, Vehicle):
            raise ValueError(f"vehicle must be a phev_marl.sim.Vehicle, got {type(vehicle).__name__}.")
        self.vehicle = vehicle
        self.kp = _k.kernel_params(vehicle)

    def wheel_demand(self, step_speed_mps: np.ndarray, accel_mps2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Demanded wheel torque [N m] and power [W] for arrays of step speeds and accelerations."""
        v = np.ascontiguousarray(step_speed_mps, dtype=np.float64)
        a = np.ascontiguousarray(accel_mps2, dtype=np.float64)
        t, p = np.empty_like(v), np.empty_like(v)
        _k.wheel_demand(self.kp.sc, v, a, t, p)
        return t, p

    def step(self, speed_mps, accel_mps2, u_mg1, u_mg2, soc, out: StepOutput | None = None,
             check: bool = True, eng_temp_c=None, ambient_temp_c=None) -> StepOutput:
        """Advance N vehicles by one ``dt_s`` step.

        Args:
            speed_mps: step (mean) speed, shape (N,) or (1,) shared by all.
            accel_mps2: step acceleration, same shape as ``speed_mps``.
            u_mg1, u_mg2: commands in [-1, 1] (clipped), shape (N,).
            soc: state of charge at the start of the step, shape (N,), inside the SoC window.
            out: a preallocated :class:`StepOutput` of size N to fill (allocated if None).
            check: validate shapes, finiteness and the SoC window (the hot paths pass False).
            eng_temp_c: engine temperature at the start of the step [deg C], shape (N,) or (1,); its
                value after the step is ``out.eng_temp_c``. None: the warm engine, held at its operating
                temperature (the model without a thermal state; docs/model.md, "Engine temperature").
            ambient_temp_c: the ambient the engine cools to [deg C], shape (N,) or (1,); None with
                ``eng_temp_c`` None (the held warm engine), required with it.
        """
        if check:
            s = _as_array("soc", soc, None)
            n = s.size
            v = _as_array("speed_mps", speed_mps, n)
            a = _as_array("accel_mps2", accel_mps2, n)
            if v.size != a.size:
                raise ValueError(f"speed_mps and accel_mps2 must have the same size, got {v.size} and {a.size}.")
            u1 = _as_array("u_mg1", u_mg1, n)
            u2 = _as_array("u_mg2", u_mg2, n)
            bat = self.vehicle.battery
            # One pass over every input (finite values, speed >= 0, SoC in its window).
            code = _k.check_step_inputs(v, a, u1, u2, s, bat.soc_min, bat.soc_max)
            if code:
                raise _input_error(code, (v, a, u1, u2, s), bat.soc_min, bat.soc_max)
            if u1.size != n:
                u1 = np.full(n, u1[0])
            if u2.size != n:
                u2 = np.full(n, u2[0])
            if out is None:
                out = StepOutput(n)
            elif out.n != n:
                raise ValueError(f"out has room for {out.n} vehicles, expected {n}.")
            if (eng_temp_c is None) != (ambient_temp_c is None):
                raise ValueError("eng_temp_c and ambient_temp_c go together: pass both (a thermal state) or "
                                 "neither (the warm engine).")
            if eng_temp_c is not None:
                eng_temp_c = _as_array("eng_temp_c", eng_temp_c, n)
                ambient_temp_c = _as_array("ambient_temp_c", ambient_temp_c, n)
                for name, arr in (("eng_temp_c", eng_temp_c), ("ambient_temp_c", ambient_temp_c)):
                    if not _k.all_finite(arr) or np.any(arr < -273.15):
                        raise ValueError(f"{name} must be finite temperatures in deg C above -273.15, got "
                                         f"{arr[:3]}.")
        else:
            v, a, u1, u2, s = speed_mps, accel_mps2, u_mg1, u_mg2, soc
            if out is None:
                out = StepOutput(s.size)
        _k.step_batch(self.kp, v, a, u1, u2, s, out.buffer, eng_temp_c, ambient_temp_c)
        return out
