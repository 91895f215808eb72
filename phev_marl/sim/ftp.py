"""The FTP-75 city test: a cold-start UDDS, a 10-minute soak with the engine off, the hot start's 505 s.

The US EPA's city test (40 CFR 86.130, 40 CFR 600.113) drives the UDDS from a cold engine that has
soaked at 20-30 deg C (bag 1, the cold transient, 0-505 s; bag 2, the stabilised phase, 505-1369 s),
stops the car with the engine off for 10 minutes, and drives the UDDS's first 505 s again (bag 3, the
hot transient). The city fuel economy weights the cold and the hot UDDS, each with the stabilised
bag 2, as 43 % and 57 % (40 CFR 600.113: ``FE = 1 / (0.43 / FE_cold + 0.57 / FE_hot)``, that is a
fuel per distance of ``0.43 x (F1 + F2) / (D1 + D2) + 0.57 x (F3 + F2) / (D3 + D2)``).

The shipped cycle ``envs/cycles/ftp75.csv`` holds the 1874 s of driving (UDDS, then its first 505 s),
without the soak; :func:`simulate_ftp75` drives it as two drives with the soak between them: the car
is off (no auxiliary load, no step), and the engine's mass cools towards the ambient by the same
explicit step the kernel takes with the engine off. docs/model.md, "Engine temperature", has the
assumptions; the hybrid's SoC is corrected per bag (charge-sustaining over the test, SAE J1711's
intent) with the vehicle's charge-equivalent efficiency.

Example:
    >>> from phev_marl.sim.ftp import simulate_ftp75
    >>> from phev_marl.control import RuleBasedController
    >>> res = simulate_ftp75(RuleBasedController, initial_soc=0.28)
    >>> sorted(res.bags)
    ['bag1', 'bag2', 'bag3']
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._data import data_root
from phev_marl.sim.core import Simulator
from phev_marl.sim.metrics import corrected_fuel_g, fuel_l_per_100km
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import STANDARD_AMBIENT_C, SimResult, simulate

FTP75_FILE = "ftp75.csv"
UDDS_END_S = 1369.0          # the first drive (bags 1 and 2) ends here in ftp75.csv
BAG1_END_S = 505.0           # the cold (and hot) transient phase
SOAK_S = 600.0               # the hot soak, engine off (40 CFR 86.130)
COLD_WEIGHT, HOT_WEIGHT = 0.43, 0.57   # 40 CFR 600.113, city fuel economy
_TRACE = ("fuel_rate_g_per_s", "mode", "soc", "eng_temp_c", "fuel_cold_g_per_s")


def load_ftp75() -> _cycles.DriveCycle:
    """The shipped FTP-75 driving schedule (1874 s, 17.77 km; the soak is not in it)."""
    return _cycles.load(data_root() / "cycles" / FTP75_FILE)


@dataclass
class FTPResult:
    """The two drives of the FTP-75 and its figures.

    Attributes:
        drives: the cold UDDS (bags 1 and 2) and the hot transient (bag 3), :class:`SimResult` each.
        bags: ``bag1``, ``bag2``, ``bag3`` -> a dict of ``fuel_g`` (map fuel with the cold friction),
            ``start_fuel_g``, ``fuel_total_g``, ``fuel_total_corrected_g`` (SoC-corrected over the bag),
            ``distance_km``, ``soc_start``, ``soc_end``, ``engine_starts``, ``cold_fuel_g`` (the cold
            engine's friction fuel, part of ``fuel_g``), ``eng_temp_end_c``.
        summary: ``fuel_city_l_per_100km`` (the EPA's 43/57 weighting, SoC-corrected, with starts),
            ``fuel_city_uncorrected_l_per_100km``, ``fuel_cold_udds_l_per_100km`` (bags 1 + 2),
            ``fuel_hot_udds_l_per_100km`` (bags 3 + 2), ``fuel_ftp75_l_per_100km`` (all three bags as
            driven, SoC-corrected), ``cold_fuel_g``, ``eng_temp_after_soak_c``, ``soak_heat_rejected_j``,
            ``soc_end``.
    """

    drives: tuple[SimResult, SimResult]
    bags: dict[str, dict[str, float]]
    summary: dict[str, float]


def soak_temperature_c(vehicle: Vehicle, temp_c: float, ambient_c: float, duration_s: float) -> float:
    """The engine temperature after ``duration_s`` with the engine off, by the kernel's own explicit step
    (``T <- T - G (T - T_amb) dt / C``, once per ``dt_s``)."""
    th = vehicle.engine_thermal
    g, k_per_j = th.conductance_w_per_k, vehicle.dt_s / th.heat_capacity_j_per_k
    t = float(temp_c)
    for _ in range(int(round(duration_s / vehicle.dt_s))):
        t = t + (0.0 - g * (t - ambient_c)) * k_per_j
    return t


def _bag(res: SimResult, lo: int, hi: int, soc_before: float, was_on: bool, vehicle: Vehicle, eta: float,
         distance_km: float) -> dict[str, float]:
    tr = res.trace
    on = tr["mode"][lo:hi] > 0
    prev = np.concatenate([[was_on], on[:-1]])
    starts = int(np.count_nonzero(on & ~prev))
    fuel = float(np.sum(tr["fuel_rate_g_per_s"][lo:hi]) * vehicle.dt_s)
    start_fuel = starts * vehicle.engine.start_fuel_g
    soc_end = float(tr["soc"][hi - 1])
    total = fuel + start_fuel
    return {
        "fuel_g": fuel, "start_fuel_g": start_fuel, "fuel_total_g": total,
        "fuel_total_corrected_g": corrected_fuel_g(total, soc_before, soc_end, vehicle, eta),
        "distance_km": distance_km, "soc_start": soc_before, "soc_end": soc_end, "engine_starts": starts,
        "cold_fuel_g": float(np.sum(tr["fuel_cold_g_per_s"][lo:hi]) * vehicle.dt_s),
        "eng_temp_end_c": float(tr["eng_temp_c"][hi - 1]),
    }


def simulate_ftp75(controller_factory: Callable[[], Any], initial_soc: float = 0.28, vehicle: Vehicle | None = None,
                   initial_engine_temp_c: float | None = STANDARD_AMBIENT_C, ambient_temp_c: float | None = None,
                   simulator: Simulator | None = None, soak_s: float = SOAK_S) -> FTPResult:
    """Drive the FTP-75: a cold-start UDDS, the soak, the hot transient; return its bags and figures.

    Args:
        controller_factory: makes the controller of each drive (a class or a function of no
            arguments): the car is switched off during the soak, so the second drive starts a fresh
            controller (its ``reset`` is called by :func:`simulate` either way).
        initial_soc: the SoC at the start of the test.
        vehicle: the vehicle; the reference car if None (ignored when ``simulator`` is given).
        initial_engine_temp_c: the engine temperature at the start, deg C: the ambient of the cold
            soak, :data:`~phev_marl.sim.simulate.STANDARD_AMBIENT_C`, by default. None: the warm
            engine throughout (the model without a thermal state; the soak then changes nothing).
        ambient_temp_c: the ambient, deg C; ``initial_engine_temp_c`` if None (the engine has soaked in
            it), or :data:`STANDARD_AMBIENT_C` for the warm engine (where it is not used).
        simulator: reuse a built :class:`Simulator`.
        soak_s: the soak between the drives, s (600 by the regulation).
    """
    if not callable(controller_factory) or (not isinstance(controller_factory, type)
                                            and hasattr(controller_factory, "reset")):
        raise ValueError(f"controller_factory must make a controller when called (a class such as "
                         f"RuleBasedController, or a function of no arguments), got {controller_factory!r}: the "
                         "test drives twice, each drive with a fresh controller.")
    if initial_engine_temp_c is None and ambient_temp_c is not None:
        raise ValueError("ambient_temp_c needs initial_engine_temp_c: the warm engine is held at its operating "
                         "temperature whatever the ambient.")
    if not soak_s >= 0.0:
        raise ValueError(f"soak_s must be >= 0 s, got {soak_s}.")
    sim = simulator if simulator is not None else Simulator(vehicle)
    veh = sim.vehicle
    eta = veh.charge_equivalent_efficiency
    cyc = load_ftp75()
    first, second = cyc.segment(0.0, UDDS_END_S), cyc.segment(UDDS_END_S, cyc.duration_s)
    if initial_engine_temp_c is not None and ambient_temp_c is None:
        ambient_temp_c = initial_engine_temp_c
    a = simulate(controller_factory(), first, float(initial_soc), simulator=sim, record=_TRACE,
                 initial_engine_temp_c=initial_engine_temp_c, ambient_temp_c=ambient_temp_c)
    k1 = int(round(BAG1_END_S / veh.dt_s))
    d1 = first.segment(0.0, BAG1_END_S).distance_km
    bag1 = _bag(a, 0, k1, float(initial_soc), False, veh, eta, d1)
    bag2 = _bag(a, k1, first.n_steps, bag1["soc_end"], bool(a.trace["mode"][k1 - 1] > 0), veh, eta,
                first.distance_km - d1)
    temp_end = float(a.trace["eng_temp_c"][-1])
    if initial_engine_temp_c is None:
        temp_soaked, soak_heat = None, 0.0
    else:
        temp_soaked = soak_temperature_c(veh, temp_end, float(ambient_temp_c), soak_s)
        soak_heat = (temp_end - temp_soaked) * veh.engine_thermal.heat_capacity_j_per_k
    b = simulate(controller_factory(), second, bag2["soc_end"], simulator=sim, record=_TRACE,
                 initial_engine_temp_c=temp_soaked, ambient_temp_c=None if temp_soaked is None else ambient_temp_c)
    bag3 = _bag(b, 0, second.n_steps, bag2["soc_end"], False, veh, eta, second.distance_km)
    bags = {"bag1": bag1, "bag2": bag2, "bag3": bag3}

    def per_km(*names: str, key: str = "fuel_total_corrected_g") -> float:
        return sum(bags[n][key] for n in names) / sum(bags[n]["distance_km"] for n in names)

    def city(key: str) -> float:   # g/km, the EPA weighting
        return COLD_WEIGHT * per_km("bag1", "bag2", key=key) + HOT_WEIGHT * per_km("bag3", "bag2", key=key)

    def l100(g_per_km: float) -> float:
        return fuel_l_per_100km(g_per_km, 1.0, veh)

    summary = {
        "fuel_city_l_per_100km": l100(city("fuel_total_corrected_g")),
        "fuel_city_uncorrected_l_per_100km": l100(city("fuel_total_g")),
        "fuel_cold_udds_l_per_100km": l100(per_km("bag1", "bag2")),
        "fuel_hot_udds_l_per_100km": l100(per_km("bag3", "bag2")),
        "fuel_ftp75_l_per_100km": l100(per_km("bag1", "bag2", "bag3")),
        "cold_fuel_g": bag1["cold_fuel_g"] + bag2["cold_fuel_g"] + bag3["cold_fuel_g"],
        "eng_temp_after_soak_c": temp_end if temp_soaked is None else temp_soaked,
        "soak_heat_rejected_j": soak_heat,
        "soc_end": bag3["soc_end"],
    }
    return FTPResult((a, b), bags, summary)
