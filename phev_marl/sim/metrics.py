"""Fuel and SoC metrics shared by every controller (definitions: docs/metrics.md).

Example:
    >>> from phev_marl.sim import load_vehicle
    >>> from phev_marl.sim.metrics import soc_error_pct
    >>> soc_error_pct(0.28, 0.29)
    3.571428571428574
"""

from __future__ import annotations

from phev_marl.sim.params import Vehicle


def fuel_l_per_100km(fuel_g: float, distance_km: float, vehicle: Vehicle) -> float:
    """Fuel volume per 100 km at the vehicle's fuel density (0.745 kg/L for the reference car)."""
    if distance_km <= 0:
        return float("nan")
    litres = fuel_g / 1000.0 / vehicle.engine.fuel_density_kg_per_l
    return float(litres / distance_km * 100.0)


def battery_energy_change_j(soc_initial: float, soc_end: float, vehicle: Vehicle) -> float:
    """Chemical energy taken from the cells, the integral of OCV over the charge: > 0 when the battery was
    run down (OCV x charge for the constant-voltage battery)."""
    bat = vehicle.battery
    return float((soc_initial - soc_end) * bat.capacity_c * bat.ocv_integral_v(soc_end, soc_initial))


def corrected_fuel_g(fuel_g: float, soc_initial: float, soc_end: float, vehicle: Vehicle,
                     efficiency: float | None = None) -> float:
    """Fuel corrected to zero SoC change.

    The battery energy used (or stored) is charged (or credited) as the fuel the model needs to
    put it back at ``efficiency``: by default :attr:`Vehicle.charge_equivalent_efficiency`, the best
    fuel-to-cell efficiency of series charging on the engine's optimal line.
    """
    eta = vehicle.charge_equivalent_efficiency if efficiency is None else efficiency
    return float(fuel_g + battery_energy_change_j(soc_initial, soc_end, vehicle) / (eta * vehicle.engine.fuel_lhv_j_per_g))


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
