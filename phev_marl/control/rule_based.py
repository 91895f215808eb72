"""The paper's conventional baseline: a documented rule set (engine on/off by SoC and power, mode by speed).

Rules, evaluated every step (docs/baselines.md, "Rule-based"):

1. **Engine on/off (hysteresis).** The engine is requested ON when ``soc < soc_on`` or the demanded
   wheel power exceeds ``p_on_w``; it is released OFF when ``soc > soc_off`` and the demand is below
   ``p_off_w``. In between, the previous state holds.
   Once started, the engine runs at least ``min_on_s`` (a start costs the vehicle's
   ``engine.start_fuel_g``; short runs would pay it for little).
2. **Engine off -> EV:** ``u_mg1 = 0``, ``u_mg2 = 1`` (MG2 covers the demand, regenerates when braking;
   the simulator closes the clutch only if MG2 is saturated).
3. **Engine on, speed >= v_parallel_mps and demand >= p_parallel_w -> parallel:** ``u_mg2 = 0`` so
   the engine takes the wheel torque through the clutch; ``u_mg1 = u_load`` adds an MG1 charging load
   while ``soc < soc_target``.
4. **Engine on otherwise -> series:** MG2 drives (``u_mg2 = 1``); MG1 generates the demanded power plus
   a charging power ``p_charge_w`` while ``soc < soc_target`` (``u_mg1 = P_gen / P_mg1_rated``),
   with at least ``p_gen_min_w`` so the engine never idles at poor efficiency.

Example:
    >>> from phev_marl.control.rule_based import RuleBasedController
    >>> from phev_marl.sim import simulate
    >>> res = simulate(RuleBasedController(), "udds", 0.28)
    >>> res.summary["shortfall_steps"]
    0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from phev_marl._validate import number
from phev_marl.control.base import BaseController
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import ControllerInput, reset_if_resized

__all__ = ["RuleBasedController", "RuleParams"]


@dataclass(frozen=True)
class RuleParams:
    """Thresholds of the rule-based controller (SI units).

    Attributes:
        soc_on: engine requested on below this SoC.
        soc_off: engine may switch off above this SoC (> soc_on: the hysteresis band).
        soc_target: charge while running below this SoC.
        p_on_w: engine requested on above this wheel power demand [W].
        p_off_w: engine may switch off only below this demand [W] (< p_on_w).
        v_parallel_mps: parallel mode at or above this speed [m/s] (the clutch closes from ~65 km/h).
        p_parallel_w: ... and at or above this demand [W].
        p_charge_w: series charging power on top of the demand while below soc_target [W].
        p_gen_min_w: least series generation when the engine runs [W].
        u_load: MG1 charging load in parallel mode while below soc_target (fraction of its torque limit).
        min_on_s: least engine run time once started [s] (FASTSim's 2016 Prius ``minFcTimeOn``, 30.3 s,
            rounded), so that the fuel of a start buys more than a few seconds of running.
    """

    soc_on: float = 0.26
    soc_off: float = 0.30
    soc_target: float = 0.29
    p_on_w: float = 40e3
    p_off_w: float = 25e3
    v_parallel_mps: float = 70.0 / 3.6
    p_parallel_w: float = 15e3
    p_charge_w: float = 10e3
    p_gen_min_w: float = 15e3
    u_load: float = 0.15
    min_on_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("soc_on", "soc_off", "soc_target"):
            number(f"RuleParams.{name}", getattr(self, name), low=0, high=1, low_open=True, high_open=True)
        if not self.soc_on < self.soc_off:
            raise ValueError(f"RuleParams.soc_on ({self.soc_on}) must be below soc_off ({self.soc_off}): "
                             "the hysteresis band needs a width.")
        if not self.p_off_w < self.p_on_w:
            raise ValueError(f"RuleParams.p_off_w ({self.p_off_w}) must be below p_on_w ({self.p_on_w}).")
        for name in ("p_on_w", "p_off_w", "v_parallel_mps", "p_parallel_w", "p_charge_w", "p_gen_min_w", "min_on_s"):
            number(f"RuleParams.{name}", getattr(self, name), low=0)
        number("RuleParams.u_load", self.u_load, low=0, high=1)


class RuleBasedController(BaseController):
    """Rule-based energy management (the paper's conventional baseline); rules in the module docstring.

    Args:
        params: the thresholds (defaults: :class:`RuleParams`).

    Example:
        >>> ctrl = RuleBasedController(RuleParams(soc_on=0.25, soc_off=0.31))
        >>> ctrl.params.soc_off
        0.31
    """

    name = "rule"

    def __init__(self, params: RuleParams | None = None) -> None:
        super().__init__()
        self.params = params if params is not None else RuleParams()
        self._on = np.zeros(0, dtype=bool)

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        super().reset(n, cycle, vehicle)
        self._on = np.zeros(n, dtype=bool)
        self._on_s = np.zeros(n)
        self._p_mg1 = vehicle.mg1.rated_power_w
        self._dt = vehicle.dt_s

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        reset_if_resized(self, obs, self._on.size)
        p = self.params
        for i in range(obs.soc.size):
            soc, p_dem, v = obs.soc[i], obs.p_dem_w[i], obs.speed_mps[i]
            if soc < p.soc_on or p_dem > p.p_on_w:
                if not self._on[i]:
                    self._on_s[i] = 0.0
                self._on[i] = True
            elif soc > p.soc_off and p_dem < p.p_off_w and self._on_s[i] >= p.min_on_s:
                self._on[i] = False
            if self._on[i]:
                self._on_s[i] += self._dt
            charging = soc < p.soc_target
            if not self._on[i] or p_dem < 0.0 and not charging:
                self._u1[i], self._u2[i] = 0.0, 1.0                     # EV (regeneration when braking)
            elif v >= p.v_parallel_mps and p_dem >= p.p_parallel_w:
                self._u1[i] = p.u_load if charging else 0.0             # parallel, optional MG1 load
                self._u2[i] = 0.0
            else:
                p_gen = max(p_dem, 0.0) + (p.p_charge_w if charging else 0.0)
                self._u1[i] = min(1.0, max(p_gen, p.p_gen_min_w) / self._p_mg1)   # series
                self._u2[i] = 1.0
        return self._u1, self._u2
