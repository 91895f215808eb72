"""Fuel and SoC metrics shared by every controller (definitions: docs/metrics.md).

Example:
    >>> from phev_marl.sim import load_vehicle
    >>> from phev_marl.sim.metrics import soc_error_pct
    >>> soc_error_pct(0.28, 0.29)
    3.571428571428574
"""

from __future__ import annotations

from typing import Any

import numpy as np

from phev_marl.sim.params import Vehicle

REPORTED_FUEL: dict[str, str] = {
    "fuel_g": "fuel_total_g",
    "fuel_l_per_100km": "fuel_total_l_per_100km",
    "fuel_corrected_g": "fuel_total_corrected_g",
    "fuel_corrected_l_per_100km": "fuel_total_corrected_l_per_100km",
}
"""The fuel every results table reports (``compare``, the trainer's end-of-run table and HParams,
``phev-marl report``), by the name of the map's own quantity: the summary's ``fuel_total_*``, with the
engine starts' fuel (docs/metrics.md). The map-only values (``fuel_g``, ...) are what the
environments accumulate and reward."""


def fuel_l_per_100km(fuel_g: float, distance_km: float, vehicle: Vehicle) -> float:
    """Fuel volume per 100 km at the vehicle's fuel density (0.745 kg/L for the reference car)."""
    if distance_km <= 0:
        return float("nan")
    litres = fuel_g / 1000.0 / vehicle.engine.fuel_density_kg_per_l
    return float(litres / distance_km * 100.0)


def _float_or_array(x: Any) -> Any:
    return float(x) if np.ndim(x) == 0 else np.asarray(x, dtype=np.float64)


def battery_energy_change_j(soc_initial: Any, soc_end: Any, vehicle: Vehicle) -> Any:
    """Chemical energy taken from the cells, the integral of OCV over the charge: > 0 when the battery was
    run down (OCV x charge for the constant-voltage battery).

    Floats give a float; arrays (one value per vehicle, as the batched env core passes) give an array,
    element by element the same formula."""
    bat = vehicle.battery
    if np.ndim(soc_initial) == 0 and np.ndim(soc_end) == 0:
        if bat.open_circuit_voltage_curve is None:  # constant OCV: its mean value is the constant
            return float((soc_initial - soc_end) * bat.capacity_c * bat.open_circuit_voltage_v)
        return float((soc_initial - soc_end) * bat.capacity_c * bat.ocv_integral_v(soc_end, soc_initial))
    s0, s1 = np.broadcast_arrays(np.asarray(soc_initial, dtype=np.float64), np.asarray(soc_end, dtype=np.float64))
    if bat.open_circuit_voltage_curve is None:  # constant OCV: the mean value is the constant
        return (s0 - s1) * bat.capacity_c * bat.open_circuit_voltage_v
    mean_v = np.array([bat.ocv_integral_v(float(b), float(a)) for a, b in zip(s0.ravel(), s1.ravel())])
    return (s0 - s1) * bat.capacity_c * mean_v.reshape(s0.shape)


def corrected_fuel_g(fuel_g: Any, soc_initial: Any, soc_end: Any, vehicle: Vehicle,
                     efficiency: float | None = None) -> Any:
    """Fuel corrected to zero SoC change.

    The battery energy used (or stored) is charged (or credited) as the fuel the model needs to
    put it back at ``efficiency``: by default :attr:`Vehicle.charge_equivalent_efficiency`, the best
    fuel-to-cell efficiency of series charging on the engine's optimal line. Floats give a float;
    arrays (one value per vehicle, as the batched env core passes) give an array.
    """
    eta = vehicle.charge_equivalent_efficiency if efficiency is None else efficiency
    return _float_or_array(fuel_g + battery_energy_change_j(soc_initial, soc_end, vehicle)
                           / (eta * vehicle.engine.fuel_lhv_j_per_g))


def soc_error_pct(soc_initial: float, soc_end: float) -> float:
    """Eq. 28: |SoC_end - SoC_initial| / SoC_initial x 100."""
    return float(abs(soc_end - soc_initial) / soc_initial * 100.0)


def saving_pct(fuel: float, baseline_fuel: float) -> float:
    """Fuel saved against a baseline, in % of the baseline (positive = less fuel than the baseline).

    NaN when the baseline used no fuel (a saving is then undefined).
    """
    if baseline_fuel == 0:
        return float("nan")
    return float((baseline_fuel - fuel) / baseline_fuel * 100.0)


def gap_to_optimum_pct(fuel: float, optimum_fuel: float) -> float:
    """How much more fuel than the DP optimum, in % of the optimum (NaN if the optimum used none)."""
    if optimum_fuel == 0:
        return float("nan")
    return float((fuel - optimum_fuel) / optimum_fuel * 100.0)
