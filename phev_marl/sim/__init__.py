"""The batched multi-mode PHEV simulator (numpy + numba; no torch, gymnasium, pettingzoo or hydra).

Example:
    >>> from phev_marl.sim import simulate, ThermostatController
    >>> res = simulate(ThermostatController(), "wltc", initial_soc=0.3)
    >>> res.summary["shortfall_steps"]
    0
"""

from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.kernel import CLAMP_BITS, FIELDS, MODE_NAMES
from phev_marl.sim.params import (
    BatteryParams,
    BodyParams,
    Curve1D,
    DrivelineParams,
    EngineParams,
    EngineThermalParams,
    MachineParams,
    Map2D,
    Vehicle,
)
from phev_marl.sim.simulate import (
    ConstantController,
    Controller,
    ControllerInput,
    SimResult,
    ThermostatController,
    energy_residual_w,
    simulate,
    summarize,
)
from phev_marl.sim.ftp import FTPResult, load_ftp75, simulate_ftp75
from phev_marl.sim.vehicle import available_vehicles, load_vehicle

__all__ = [
    "BatteryParams", "BodyParams", "CLAMP_BITS", "ConstantController", "Controller", "ControllerInput", "Curve1D",
    "DrivelineParams", "EngineParams", "EngineThermalParams", "FIELDS", "FTPResult", "MODE_NAMES", "MachineParams", "Map2D", "SimResult",
    "Simulator", "StepOutput", "ThermostatController", "Vehicle", "available_vehicles", "energy_residual_w",
    "load_ftp75", "load_vehicle", "simulate", "simulate_ftp75", "summarize",
]
