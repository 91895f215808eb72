"""The one env core: N vehicles in one :class:`~phev_marl.sim.Simulator`, with observations, rewards and info.

:class:`BatchedCore` holds everything every view of the env shares: argument validation, the
cycle's precomputed demand and observation table, the per-vehicle episode state, one kernel call per
step for all N vehicles, the rewards (:func:`phev_marl.envs.rewards.step_reward_terms`) and the
info. The PettingZoo env and the Gymnasium envs are its N = 1 views; the batched TorchRL env
(:mod:`phev_marl.envs.torchrl_env`) and the Gymnasium vector envs its N-vehicle views. No physics
lives here.

Each vehicle has its own episode: its own cycle (with a cycle mix, one entry of the mix drawn at
each of its resets; the learning cycle with its phase order reshuffled at each reset), its own
initial SoC (fixed, or uniform in a range) and its own random stream. Every cycle variant (a phase
order, or a cycle of the mix) has one row of the demand and observation table, padded to the longest
variant; each vehicle's episode ends after its own variant's steps. A batched view seeded with
``seed`` gives vehicle ``i`` the stream of a single env reset with ``seed=vehicle_seeds(seed, N)[i]``,
so N separate envs reproduce a batch exactly.

Example:
    >>> import numpy as np
    >>> core = BatchedCore(3, cycle="udds")
    >>> core.reset(np.arange(3), [np.random.default_rng(i) for i in range(3)])
    >>> core.advance(np.zeros(3), np.ones(3))  # a_mg1 = 0: MG1 at half load, the engine charges at a standstill
    >>> core.k.tolist(), bool(np.all(core.soc > core.initial_soc))
    ([1, 1, 1], True)
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._validate import integer
from phev_marl._validate import number as finite_number  # the project's one number validator
from phev_marl.envs.observation import ObservationLayout
from phev_marl.envs.rewards import step_reward_terms
from phev_marl.sim.kernel import FIELD_INDEX, MODE_NAMES, MODE_SERIES
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import RPM_PER_RAD_PER_S, Vehicle
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["AGENTS", "CHARGE_CEILING_BAND", "INFO_KEYS", "MG1_ON_THRESHOLD", "MULTI_ONLY_ARGUMENTS", "BatchedCore", "EnvArgumentError", "EnvArguments",
           "action_array", "charge_guard", "check_charge_ceiling", "check_env_arguments", "cycle_mix", "engine_hold", "finite_number", "track_engine",
           "joint_commands", "sim_commands", "single_commands", "vehicle_seeds"]

AGENTS: tuple[str, str] = ("mg1", "mg2")
"""Agent names: ``mg1`` commands the generator MG1, ``mg2`` the traction motor MG2."""

MULTI_ONLY_ARGUMENTS: tuple[str, ...] = ("relevance_ratio", "mg1_start_cost", "mg2_soc_term")
"""Env arguments of the two-agent hand-shaking rewards only: the single-agent and joint views refuse them."""

MG1_ON_THRESHOLD: float = 0.02
"""Smallest MG1 load fraction that turns the engine on in series mode; below it MG1 is idle."""

# The env's argument defaults, once for every view (the training config's own values live in conf/).
DEFAULT_CYCLE: str = "learning"
"""The training cycle: the paper's four phases, reshuffled at every reset."""
DEFAULT_INITIAL_SOC: float = 0.28
"""The paper's initial SoC (Table 8's middle case)."""
DEFAULT_ALPHA: float = 0.1
"""Reward scale of power losses, 1/kW (docs/env.md, Rewards)."""
DEFAULT_BETA_LOW: float = 300.0
"""SoC-deficit weight of eq. 23 (calibration: docs/env.md)."""
DEFAULT_BETA_HIGH: float = 0.0
"""SoC-surplus weight; 0 is the paper's eq. 23."""
DEFAULT_EQUIVALENCE_FACTOR: float = 1.0
"""Price of cell energy in ``r_global``, J of loss per J (:func:`~phev_marl.envs.rewards.global_term`); 1 is eq. 25."""
DEFAULT_RELEVANCE_RATIO: float = 0.2
"""R_rel of eq. 24, the paper's best."""
DEFAULT_SOC_SHAPING: float = 0.99
"""Discount of the potential-based SoC shaping; 0 = off."""
DEFAULT_MG1_MIN_LOAD: float = 0.0
"""MG1's minimum generating command; 0 is the plain load fraction (the paper's)."""

INFO_KEYS: tuple[str, ...] = (
    "fuel_g", "fuel_corrected_g", "soc", "p_loss_kw", "loss_eng_kw", "loss_batt_kw", "mode", "t_dem_nm",
    "wheel_power_kw", "shortfall_nm", "eng_speed_rpm", "eng_torque_nm", "mg1_torque_nm", "mg2_torque_nm",
    "battery_power_kw", "r_global", "r_local", "action_clipped", "soc_initial", "engine_starts", "fuel_total_g",
    "distance_km",
)
"""Keys of every ``info`` dict, at reset and at every step; every value is a Python float (one vehicle)
or a float array (a batch)."""

_F = FIELD_INDEX
# Kernel output rows the info reads directly: info key -> (row, scale).
_INFO_ROWS: dict[str, tuple[int, float]] = {
    "loss_batt_kw": (_F["loss_batt_w"], 1e-3),
    "mode": (_F["mode"], 1.0),
    "t_dem_nm": (_F["t_dem_nm"], 1.0),
    "wheel_power_kw": (_F["p_wheel_w"], 1e-3),
    "shortfall_nm": (_F["shortfall_nm"], 1.0),
    "eng_speed_rpm": (_F["eng_speed_rad_per_s"], RPM_PER_RAD_PER_S),
    "eng_torque_nm": (_F["eng_torque_nm"], 1.0),
    "mg1_torque_nm": (_F["mg1_torque_nm"], 1.0),
    "mg2_torque_nm": (_F["mg2_torque_nm"], 1.0),
    "battery_power_kw": (_F["p_batt_w"], 1e-3),
}
_I_SOC, _I_FUEL, _I_P_LOSS, _I_LOSS_ENG = _F["soc"], _F["fuel_rate_g_per_s"], _F["p_loss_w"], _F["loss_eng_w"]
_I_P_CHEM = _F["p_batt_internal_w"]
_I_LOSS_MG1, _I_LOSS_MG2, _I_P_BRAKE, _I_MODE = _F["loss_mg1_w"], _F["loss_mg2_w"], _F["p_brake_w"], _F["mode"]

_LEARNING_ORDERS: tuple[tuple[int, ...], ...] = tuple(itertools.permutations(range(len(_cycles.LEARNING_PHASES))))
"""Every phase order of the learning cycle; a vehicle's cycle variant is its order's index here."""
_ORDER_INDEX: dict[tuple[int, ...], int] = {o: i for i, o in enumerate(_LEARNING_ORDERS)}


def cycle_mix(cycle: Any) -> list[_cycles.DriveCycle | None]:
    """The entries of an env's ``cycle`` argument: one cycle, or a mix of them (each episode draws one).

    ``cycle`` is ``"learning"`` (the learning cycle, its phases reshuffled at every reset: ``None``
    here), any other name or CSV path :func:`phev_marl.cycles.load` takes, a
    :class:`~phev_marl.cycles.DriveCycle`, or a non-empty list of those (an entry named twice is
    drawn twice as often). ValueError naming the entry otherwise.

    Example:
        >>> [None if e is None else e.name for e in cycle_mix(["learning", "us06"])]
        [None, 'us06']
    """
    many = isinstance(cycle, Sequence) and not isinstance(cycle, str)
    items = list(cycle) if many else [cycle]
    if not items:
        raise ValueError("cycle is an empty list; give a cycle name such as 'learning', or a list of them "
                         "such as ['learning', 'us06'].")
    entries: list[_cycles.DriveCycle | None] = []
    for n, item in enumerate(items):
        if isinstance(item, str) and item.strip().lower() == "learning":
            entries.append(None)
            continue
        try:
            entries.append(_cycles.load(item))  # ValueError for an unknown name, a bad file or a wrong type
        except (ValueError, OSError) as exc:
            raise ValueError(f"cycle[{n}]: {exc}" if many else str(exc)) from None
    return entries


def vehicle_seeds(seed: int, n: int) -> list[int]:
    """The per-vehicle seeds of a batch seeded with ``seed``: ``[seed, seed + 1, ..., seed + n - 1]``,
    Gymnasium's convention for vector envs (``SyncVectorEnv.reset(seed=seed)``). Vehicle ``i`` draws
    exactly what a single env reset with ``seed=vehicle_seeds(seed, n)[i]`` draws; each seed goes
    through numpy's ``SeedSequence``, so neighbouring seeds give independent streams.

    Example:
        >>> vehicle_seeds(7, 3)
        [7, 8, 9]
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}.")
    return [int(seed) + i for i in range(int(n))]


def sim_commands(a_mg1: Any, a_mg2: Any, engine_on: Any = None, start_threshold: float = MG1_ON_THRESHOLD,
                 min_load: float = 0.0, hold: Any = None) -> tuple[Any, Any]:
    """The simulator's commands for the agents' actions (both in [-1, 1]; floats or arrays).

    MG1's action is a load fraction ``g = (a_mg1 + 1) / 2`` in [0, 1]: -1 means MG1 idle (engine off
    unless the clutch closes), +1 full load (series: full generation; parallel: full MG1 load on the
    engine). Loads below :data:`MG1_ON_THRESHOLD` are idle, so a saturated actor output is truly EV
    and not an idling engine. The whole range moves the operating point (no dead half-range, which
    would give DDPG no gradient). MG2's action is passed through (eq. 21).

    Two options of the env (``mg1_start_threshold``, ``mg1_min_load``; defaults: the mapping above):

    * **hysteresis**: a vehicle whose engine was off in the last step (``engine_on`` False, or None)
      needs ``g >= start_threshold`` to generate; one whose engine ran keeps generating down to
      :data:`MG1_ON_THRESHOLD`. A noisy load near the threshold then does not start and stop the
      engine every second; only ``[MG1_ON_THRESHOLD, start_threshold)`` from a stopped engine is EV.
    * **minimum load**: when MG1 generates, its command is ``min_load + (1 - min_load) * g``, so the
      engine never runs on the optimal line below ``min_load`` of MG1's rated power (where it is
      inefficient: 23 % at 5 % load, 36 % at 20 %, docs/env.md); the command still rises with ``g``
      over the whole generating range. In parallel mode the same command is MG1's load on the engine.
    * **minimum run time** (``mg1_min_on_s``): where ``hold`` is True (an engine that started less
      than ``mg1_min_on_s`` steps ago; :func:`engine_hold`) MG1 keeps generating, at least at
      :data:`MG1_ON_THRESHOLD`, so a start buys that much running, as the rule-based and ECMS
      controllers do.

    Example:
        >>> sim_commands(-1.0, 1.0), sim_commands(1.0, 0.5)
        ((0.0, 1.0), (1.0, 0.5))
        >>> sim_commands(-0.9, 0.0, engine_on=False, start_threshold=0.1)  # g = 0.05: the engine stays off
        (0.0, 0.0)
        >>> u1, _ = sim_commands(-0.9, 0.0, engine_on=True, start_threshold=0.1, min_load=0.2)  # it runs
        >>> round(u1, 12)  # 0.2 + 0.8 g
        0.24
    """
    g = 0.5 * (a_mg1 + 1.0)
    if hold is not None:
        g = np.where(hold, np.maximum(g, MG1_ON_THRESHOLD), g) if isinstance(a_mg1, np.ndarray) else (
            max(g, MG1_ON_THRESHOLD) if hold else g)
    if isinstance(a_mg1, np.ndarray):
        if engine_on is None or start_threshold == MG1_ON_THRESHOLD:
            on = g >= (start_threshold if engine_on is None else MG1_ON_THRESHOLD)
        else:
            on = g >= np.where(engine_on, MG1_ON_THRESHOLD, start_threshold)
        load = g if min_load == 0.0 else min_load + (1.0 - min_load) * g
        return np.where(on, load, 0.0), a_mg2
    thr = MG1_ON_THRESHOLD if engine_on else start_threshold
    if g < thr:
        return 0.0, a_mg2
    return (g if min_load == 0.0 else min_load + (1.0 - min_load) * g), a_mg2


def track_engine(on: np.ndarray, engine_on: np.ndarray, run_s: np.ndarray) -> None:
    """After a step, in place: ``engine_on`` = whether the engine ran (``on``), ``run_s`` = steps it has
    run since its last start, this one included (0 when off). The env and every learned controller
    keep their engine state with this one update."""
    engine_on[:] = on
    run_s += 1
    run_s *= on


def engine_hold(engine_on: np.ndarray, run_s: np.ndarray, min_on_s: int) -> np.ndarray | None:
    """Which engines must keep running (:func:`sim_commands`' ``hold``): on in the last step and run
    for fewer than ``min_on_s`` steps (``run_s``, counting the step of the start); None if
    ``min_on_s == 0``. The env and every learned controller call this one rule."""
    if min_on_s <= 0:
        return None
    return engine_on & (run_s < min_on_s)


CHARGE_CEILING_BAND: float = 0.003
"""Hysteresis of the charge ceiling, 1 of SoC: a vehicle stopped at the ceiling may charge again
once its seen SoC is this far below it (:func:`charge_guard`)."""


def check_charge_ceiling(value: Any) -> float | None:
    """The ``charge_ceiling`` argument checked: None (no ceiling) or a SoC margin in (band, 0.1];
    ValueError naming it otherwise. The env and every learned controller (and exported file) check it here."""
    if value is None:
        return None
    return finite_number("charge_ceiling", value, low=CHARGE_CEILING_BAND, low_open=True, high=0.1,
                         hint="SoC above the target, e.g. 0.012; null = no ceiling")


def charge_guard(u_mg1: np.ndarray, u_mg2: np.ndarray, soc_seen: np.ndarray, ceiling: np.ndarray,
                 blocked: np.ndarray, band: float = CHARGE_CEILING_BAND) -> None:
    """The charge ceiling (env option ``charge_ceiling``), in place on the simulator's commands.

    A vehicle is *blocked* from the step where its seen SoC (the SoC plus what an electric stop from
    its speed would return, :meth:`~phev_marl.sim.Vehicle.braking_soc`) reaches ``ceiling`` (its
    target plus ``charge_ceiling``) until it falls to ``ceiling - band``. While blocked, the
    engine may not charge the battery: MG1's command is 0 (idle: series becomes EV, parallel drives
    on the engine alone, even within a started engine's minimum run time) and MG2's is not below 0
    (no parallel load shifting); braking still regenerates, and the battery limiter may still force
    generation. ``blocked`` (bool, one per vehicle) is the state the caller keeps (False at a reset).
    The env and every learned controller call this one rule.

    Example:
        >>> u1, u2, blocked = np.array([0.5, 0.5]), np.array([-0.2, -0.2]), np.zeros(2, dtype=bool)
        >>> charge_guard(u1, u2, np.array([0.30, 0.31]), np.array([0.31, 0.31]), blocked)
        >>> u1.tolist(), u2.tolist(), blocked.tolist()
        ([0.5, 0.0], [-0.2, 0.0], [False, True])
    """
    np.copyto(blocked, np.where(blocked, soc_seen > ceiling - band, soc_seen >= ceiling))
    u_mg1[blocked] = 0.0
    np.maximum(u_mg2, 0.0, out=u_mg2, where=blocked)


def _resolve_vehicle(vehicle: Vehicle | str | None, soc_window: Sequence[float] | None) -> Vehicle:
    if vehicle is None or isinstance(vehicle, str):
        veh = load_vehicle(vehicle)  # raises ValueError naming the shipped vehicles
    elif isinstance(vehicle, Vehicle):
        veh = vehicle
    else:
        raise ValueError(
            f"vehicle must be None (the reference car), a shipped vehicle name or a phev_marl.sim.Vehicle, "
            f"got {type(vehicle).__name__}."
        )
    if soc_window is None:
        return veh
    if isinstance(soc_window, (str, bytes)) or not isinstance(soc_window, Sequence) or len(soc_window) != 2:
        raise ValueError(f"soc_window must be None or a (soc_min, soc_max) pair, got {soc_window!r}.")
    lo = finite_number("soc_window[0]", soc_window[0])
    hi = finite_number("soc_window[1]", soc_window[1])
    try:
        battery = dataclasses.replace(veh.battery, soc_min=lo, soc_max=hi)
    except ValueError as exc:
        raise ValueError(f"soc_window={tuple(soc_window)!r} is not a valid SoC window: {exc}") from None
    return dataclasses.replace(veh, battery=battery)


def _resolve_initial_soc(initial_soc: Any, battery: Any) -> tuple[float, float]:
    if isinstance(initial_soc, (str, bytes)):
        raise ValueError(f"initial_soc must be a float or a (low, high) pair, got {initial_soc!r}.")
    if isinstance(initial_soc, (Sequence, np.ndarray)):
        if len(initial_soc) != 2:
            raise ValueError(f"initial_soc as a range must be a (low, high) pair, got {initial_soc!r}.")
        lo = finite_number("initial_soc[0]", initial_soc[0])
        hi = finite_number("initial_soc[1]", initial_soc[1])
        if not lo <= hi:
            raise ValueError(f"initial_soc range {initial_soc!r} must have low <= high.")
        battery.check_soc("initial_soc", [lo, hi])
    else:
        lo = hi = finite_number("initial_soc", initial_soc)
        battery.check_soc("initial_soc", lo)
    return lo, hi


class EnvArgumentError(ValueError):
    """An env argument is wrong; ``argument`` names it (the config layer maps it to ``env.<argument>``)."""

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(message)
        self.argument = argument


@dataclasses.dataclass(frozen=True)
class EnvArguments:
    """The validated arguments of the env (what :func:`check_env_arguments` returns)."""

    vehicle: Vehicle
    initial_soc_range: tuple[float, float]
    soc_ref: float | None
    soc_shaping: float
    alpha: float
    beta_low: float
    relevance_ratio: float
    reward_includes_motor_losses: bool
    layout: ObservationLayout
    beta_high: float
    mg1_start_threshold: float
    mg1_min_load: float
    mg1_start_cost: bool
    equivalence_factor: float
    mg2_soc_term: bool
    mg1_min_on_s: int
    braking_soc: bool
    soc_ref_offset: float
    charge_ceiling: float | None


def check_env_arguments(*, vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                        initial_soc: float | Sequence[float] = DEFAULT_INITIAL_SOC, observation: Sequence[str] | None = None,
                        alpha: float = DEFAULT_ALPHA, beta_low: float = DEFAULT_BETA_LOW, relevance_ratio: float = DEFAULT_RELEVANCE_RATIO,
                        soc_ref: float | None = None, reward_includes_motor_losses: bool = False,
                        soc_shaping: float = DEFAULT_SOC_SHAPING, mg1_start_threshold: float = MG1_ON_THRESHOLD,
                        mg1_min_load: float = DEFAULT_MG1_MIN_LOAD, mg1_start_cost: bool = False,
                        beta_high: float = DEFAULT_BETA_HIGH,
                        equivalence_factor: float = DEFAULT_EQUIVALENCE_FACTOR,
                        mg2_soc_term: bool = False, mg1_min_on_s: int = 0, braking_soc: bool = False,
                        soc_ref_offset: float = 0.0, charge_ceiling: float | None = None) -> EnvArguments:
    """The one check of the env's arguments (everything but the cycle), used by every env view and by
    the training config's validation (:func:`phev_marl.train.config.validate`) before any work.

    Raises:
        EnvArgumentError: (a ``ValueError``) naming the argument, what was expected and the fix.
    """
    def arg(name: str, fn: Any, *a: Any, **kw: Any) -> Any:
        try:
            return fn(*a, **kw)
        except EnvArgumentError:
            raise
        except ValueError as exc:
            raise EnvArgumentError(name, str(exc)) from None

    veh = arg("vehicle", _resolve_vehicle, vehicle, soc_window)
    bat = veh.battery
    shaping = arg("soc_shaping", finite_number, "soc_shaping", soc_shaping, low=0.0, high=0.999999)
    alpha_ = arg("alpha", finite_number, "alpha", alpha, low=0.0, low_open=True)
    beta = arg("beta_low", finite_number, "beta_low", beta_low, low=0.0)
    beta_hi = arg("beta_high", finite_number, "beta_high", beta_high, low=0.0)
    rel = arg("relevance_ratio", finite_number, "relevance_ratio", relevance_ratio, low=0.0, high=1.0)
    s_eq = arg("equivalence_factor", finite_number, "equivalence_factor", equivalence_factor, low=0.0, high=20.0)
    for flag, value in (("reward_includes_motor_losses", reward_includes_motor_losses),
                        ("mg1_start_cost", mg1_start_cost), ("mg2_soc_term", mg2_soc_term),
                        ("braking_soc", braking_soc)):
        if not isinstance(value, (bool, np.bool_)):
            raise EnvArgumentError(flag, f"{flag} must be True or False, got {value!r}.")
    start = arg("mg1_start_threshold", finite_number, "mg1_start_threshold", mg1_start_threshold,
                low=MG1_ON_THRESHOLD, high=0.5)
    min_load = arg("mg1_min_load", finite_number, "mg1_min_load", mg1_min_load, low=0.0, high=0.9)
    min_on = arg("mg1_min_on_s", integer, "mg1_min_on_s", mg1_min_on_s, low=0, high=600,
                 hint="1 s steps, 0 = no minimum run time")
    offset = arg("soc_ref_offset", finite_number, "soc_ref_offset", soc_ref_offset, low=0.0, high=0.1)
    if offset > 0.0 and soc_ref is not None:
        raise EnvArgumentError("soc_ref_offset", f"soc_ref_offset={offset} moves each episode's target away from its "
                               f"initial SoC, but soc_ref={soc_ref} fixes the target; set one of them.")
    ceiling = arg("charge_ceiling", check_charge_ceiling, charge_ceiling)
    ref: float | None = None
    if soc_ref is not None:
        ref = arg("soc_ref", finite_number, "soc_ref", soc_ref)
        arg("soc_ref", bat.check_soc, "soc_ref", ref)
    soc_range = arg("initial_soc", _resolve_initial_soc, initial_soc, bat)
    layout = arg("observation", ObservationLayout, observation, veh)
    return EnvArguments(vehicle=veh, initial_soc_range=soc_range, soc_ref=ref, soc_shaping=shaping, alpha=alpha_,
                        beta_low=beta, relevance_ratio=rel,
                        reward_includes_motor_losses=bool(reward_includes_motor_losses), layout=layout,
                        beta_high=beta_hi, mg1_start_threshold=start, mg1_min_load=min_load,
                        mg1_start_cost=bool(mg1_start_cost), equivalence_factor=s_eq,
                        mg2_soc_term=bool(mg2_soc_term), mg1_min_on_s=min_on, braking_soc=bool(braking_soc),
                        soc_ref_offset=offset, charge_ceiling=ceiling)


class BatchedCore:
    """State, observation, reward and info of N vehicles, shared by every env view.

    The views own the seeding (they pass one generator per resetting vehicle) and the action checks
    (:meth:`check_actions`); :meth:`advance` takes commands already in [-1, 1]. Arguments are those of
    :class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv` (see there), validated here, plus
    ``num_envs``.

    Per-vehicle state (arrays of shape (N,)): ``k`` (steps driven), ``variant`` (index of the cycle
    variant, i.e. the learning cycle's phase order), ``soc``, ``initial_soc``, ``soc_ref``,
    ``n_clipped``, ``failed``, ``prev_u`` (N, 2), the last step's reward terms ``r_global``,
    ``r_soc`` and ``r_engine`` and its ``p_loss_kw`` / ``loss_eng_kw``; ``out`` holds the last kernel
    outputs.
    """

    def __init__(self, num_envs: int = 1, cycle: str | Any = DEFAULT_CYCLE, initial_soc: float | Sequence[float] = DEFAULT_INITIAL_SOC,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 observation: Sequence[str] | None = None, alpha: float = DEFAULT_ALPHA, beta_low: float = DEFAULT_BETA_LOW,
                 relevance_ratio: float = DEFAULT_RELEVANCE_RATIO, soc_ref: float | None = None,
                 reward_includes_motor_losses: bool = False, soc_shaping: float = DEFAULT_SOC_SHAPING,
                 mg1_start_threshold: float = MG1_ON_THRESHOLD, mg1_min_load: float = DEFAULT_MG1_MIN_LOAD,
                 mg1_start_cost: bool = False, beta_high: float = DEFAULT_BETA_HIGH,
                 equivalence_factor: float = DEFAULT_EQUIVALENCE_FACTOR, mg2_soc_term: bool = False,
                 mg1_min_on_s: int = 0, braking_soc: bool = False, soc_ref_offset: float = 0.0,
                 charge_ceiling: float | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
        self.n = n = int(num_envs)
        args = check_env_arguments(vehicle=vehicle, soc_window=soc_window, initial_soc=initial_soc,
                                   observation=observation, alpha=alpha, beta_low=beta_low, beta_high=beta_high,
                                   relevance_ratio=relevance_ratio, soc_ref=soc_ref,
                                   reward_includes_motor_losses=reward_includes_motor_losses,
                                   soc_shaping=soc_shaping, mg1_start_threshold=mg1_start_threshold,
                                   mg1_min_load=mg1_min_load, mg1_start_cost=mg1_start_cost,
                                   equivalence_factor=equivalence_factor, mg2_soc_term=mg2_soc_term,
                                   mg1_min_on_s=mg1_min_on_s, braking_soc=braking_soc,
                                   soc_ref_offset=soc_ref_offset, charge_ceiling=charge_ceiling)
        self.vehicle = args.vehicle
        bat = self.vehicle.battery
        self.soc_min, self.soc_max = float(bat.soc_min), float(bat.soc_max)
        self.soc_shaping, self.alpha, self.beta_low = args.soc_shaping, args.alpha, args.beta_low
        self.relevance_ratio = args.relevance_ratio
        self.reward_includes_motor_losses = args.reward_includes_motor_losses
        self.soc_ref_fixed: float | None = args.soc_ref
        self.initial_soc_range = args.initial_soc_range
        self.layout = args.layout
        self.beta_high = args.beta_high
        self.mg1_start_threshold, self.mg1_min_load = args.mg1_start_threshold, args.mg1_min_load
        self.mg1_start_cost = args.mg1_start_cost
        self.equivalence_factor = args.equivalence_factor
        self.mg2_soc_term = args.mg2_soc_term
        self.mg1_min_on_s = args.mg1_min_on_s
        self.braking_soc = args.braking_soc
        self.soc_ref_offset = args.soc_ref_offset
        self.charge_ceiling = args.charge_ceiling
        self.observation = self.layout.names
        self.obs_size = self.layout.size
        self.t_ref_nm = self.layout.t_ref_nm

        # Cycle variants: per entry of the mix, the 24 phase orders of the reshuffled learning cycle
        # (built at their first draw) or the one fixed cycle (built here).
        entries = cycle_mix(cycle)
        self._entry_first: list[int] = []  # the entry's first variant index
        fixed: dict[int, _cycles.DriveCycle] = {}
        n_variants = 0
        for entry in entries:
            self._entry_first.append(n_variants)
            if entry is None:
                n_variants += len(_LEARNING_ORDERS)
            else:
                fixed[n_variants] = entry
                n_variants += 1
        learning = _cycles.learning_cycle_fixed()  # every phase order has its steps
        templates = [learning if e is None else e for e in entries]
        for template in templates:
            if abs(template.dt_s - self.vehicle.dt_s) > 1e-12:
                raise ValueError(f"cycle {template.name!r}: its step {template.dt_s} s differs from the vehicle's "
                                 f"dt_s {self.vehicle.dt_s} s.")
        self._entries = entries
        self.n_steps = steps = max(int(t.n_steps) for t in templates)
        """The longest cycle's steps (each vehicle's episode lasts its own cycle's: :attr:`episode_steps`)."""
        self.dt_s = float(self.vehicle.dt_s)
        self.sim = Simulator(self.vehicle)
        self.vehicle.charge_equivalent_efficiency  # derive (and cache on the vehicle) before the first step
        self.cycles: list[_cycles.DriveCycle | None] = [None] * n_variants
        # A phase order's steps are the learning cycle's; a fixed cycle's are set when it is built.
        self.variant_steps = np.full(n_variants, learning.n_steps, dtype=np.int64)
        self.speed_mps = np.zeros((n_variants, steps))
        self.accel_mps2 = np.zeros((n_variants, steps))
        self.t_dem_nm = np.zeros((n_variants, steps))
        self.distance_km = np.zeros((n_variants, steps + 1))  # distance driven before step k, km
        # With braking_soc or charge_ceiling: the SoC a stop from sample k's speed returns (what the SoC
        # term and feature add; what the ceiling counts).
        self.braking_soc_k = np.zeros((n_variants, steps + 1))
        self.table = np.zeros((n_variants, steps + 1, self.obs_size), dtype=np.float32)
        for j, template in fixed.items():
            self._build_variant(j, template)

        # Per-vehicle episode state (set by reset).
        self.variant = np.zeros(n, dtype=np.int64)
        self.k = np.zeros(n, dtype=np.int64)
        self.episode_steps = np.full(n, int(self.variant_steps[0]), dtype=np.int64)  # of each one's cycle
        self.started = np.zeros(n, dtype=bool)
        self.soc = np.full(n, self.initial_soc_range[0])
        self.initial_soc = self.soc.copy()
        self.soc_ref = self.soc.copy()
        self.fuel_rate_sum_g_per_s = np.zeros(n)
        self.n_clipped = np.zeros(n, dtype=np.int64)
        self.prev_u = np.zeros((n, 2))
        self.failed = np.zeros(n, dtype=bool)
        self.engine_on = np.zeros(n, dtype=bool)  # the engine ran in the last step
        self.engine_run_s = np.zeros(n, dtype=np.int64)  # steps it has run since its last start (0: off)
        self.engine_starts = np.zeros(n, dtype=np.int64)
        self.charge_blocked = np.zeros(n, dtype=bool)  # at the charge ceiling (charge_guard's state)
        self._ceiling_buf = (np.zeros(n), np.zeros(n), np.zeros(n))  # MG2 command, seen SoC, ceiling
        # Each vehicle's generator state just before its latest reset drew from it: a trainer that
        # restores these and resets again replays the same episodes (phev_marl.train.trainer, resume).
        self.rng_state_at_reset: list[dict[str, Any] | None] = [None] * n
        eng = self.vehicle.engine
        self._start_loss_w = float(eng.start_fuel_g * eng.fuel_lhv_j_per_g / self.vehicle.dt_s)
        self.r_global = np.zeros(n)
        self.r_soc = np.zeros(n)
        self.r_local_mg1 = np.zeros(n)  # MG1's local term: r_soc, plus the start's loss with mg1_start_cost
        self.r_engine = np.zeros(n)
        self.r_local_mg2 = np.zeros(n)
        self.p_loss_kw = np.zeros(n)
        self.loss_eng_kw = np.zeros(n)
        self.out = StepOutput(n)
        self.out.buffer[:] = 0.0
        self._v, self._a = np.zeros(n), np.zeros(n)
        self._soc_seen = (np.zeros(n), np.zeros(n))  # with braking_soc: the SoC before and after, as rewarded

    # -- cycles ----------------------------------------------------------------------------------

    def _build_variant(self, j: int, cyc: _cycles.DriveCycle) -> None:
        """Fill variant ``j``'s rows (steps beyond its cycle's stay zero: no vehicle reaches them)."""
        m = int(cyc.n_steps)
        speed = np.ascontiguousarray(cyc.step_speed_mps, dtype=np.float64)
        accel = np.ascontiguousarray(cyc.accel_mps2, dtype=np.float64)
        t_dem, _ = self.sim.wheel_demand(speed, accel)
        self.speed_mps[j, :m], self.accel_mps2[j, :m], self.t_dem_nm[j, :m] = speed, accel, t_dem
        self.distance_km[j, 1:m + 1] = np.cumsum(speed * self.dt_s) * 1e-3
        if self.braking_soc or self.charge_ceiling is not None:
            self.braking_soc_k[j, :m + 1] = self.vehicle.braking_soc(cyc.speed_mps)
        self.table[j, :m + 1] = self.layout.cycle_table(t_dem, speed, accel, float(cyc.speed_mps[-1]))
        self.variant_steps[j] = m
        self.cycles[j] = cyc

    def cycle_of(self, i: int) -> _cycles.DriveCycle | None:
        """The cycle vehicle ``i`` drives this episode (None before its first reset)."""
        return self.cycles[int(self.variant[i])] if self.started[i] else None

    # -- episodes --------------------------------------------------------------------------------

    def reset(self, indices: np.ndarray | Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """Start a new episode for the vehicles ``indices``, drawing from ``rngs`` (one per index, in order).

        Each draws, in this order, the entry of a cycle mix (``rng.integers(len(mix))``; nothing for one
        cycle), the learning cycle's phase order (``rng.permutation(4)``, as
        :func:`phev_marl.cycles.learning_cycle`) if that entry is the reshuffled learning cycle, then
        the initial SoC (``rng.uniform(low, high)``) if it is a range, then the target's offset from
        it (``rng.uniform(-d, d)``) if ``soc_ref_offset = d > 0``. The other vehicles are left
        untouched.
        """
        lo, hi = self.initial_soc_range
        entries = self._entries
        for i, rng in zip(np.asarray(indices, dtype=np.int64).tolist(), rngs):
            self.rng_state_at_reset[i] = rng.bit_generator.state  # to replay this reset (exact resume)
            e = int(rng.integers(len(entries))) if len(entries) > 1 else 0
            j = self._entry_first[e]
            if entries[e] is None:
                order = tuple(int(x) for x in rng.permutation(len(_cycles.LEARNING_PHASES)))
                j += _ORDER_INDEX[order]
                if self.cycles[j] is None:
                    self._build_variant(j, _cycles.learning_cycle_for_order(order))
            self.variant[i] = j
            self.episode_steps[i] = self.variant_steps[j]
            soc0 = lo if lo == hi else float(rng.uniform(lo, hi))
            self.initial_soc[i] = self.soc[i] = soc0
            self.soc_ref[i] = soc0 if self.soc_ref_fixed is None else self.soc_ref_fixed
            if self.soc_ref_offset > 0.0:  # a target off the start: the episode opens with a deviation to correct
                ref = soc0 + float(rng.uniform(-self.soc_ref_offset, self.soc_ref_offset))
                self.soc_ref[i] = min(max(ref, self.soc_min), self.soc_max)
        idx = np.asarray(indices, dtype=np.int64)
        self.k[idx] = 0
        self.started[idx] = True
        self.fuel_rate_sum_g_per_s[idx] = 0.0
        self.n_clipped[idx] = 0
        self.prev_u[idx] = 0.0
        self.failed[idx] = False
        self.engine_on[idx] = False
        self.engine_run_s[idx] = 0
        self.engine_starts[idx] = 0
        self.charge_blocked[idx] = False
        for arr in (self.r_global, self.r_soc, self.r_local_mg1, self.r_engine, self.r_local_mg2, self.p_loss_kw,
                    self.loss_eng_kw):
            arr[idx] = 0.0

    @property
    def done(self) -> np.ndarray:
        """Per vehicle: the last step of the cycle was driven, or the state failed."""
        return (self.k >= self.episode_steps) | self.failed

    @property
    def stepped(self) -> np.ndarray:
        """Per vehicle: it drove a step this episode (the info then shows step quantities)."""
        return self.k > 0

    @property
    def truncated(self) -> np.ndarray:
        """Per vehicle: the cycle ended (a truncation, not a termination)."""
        return (self.k >= self.episode_steps) & ~self.failed

    # -- actions ---------------------------------------------------------------------------------

    def check_actions(self, u: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """Actions (N, m) float64 clipped to [-1, 1]; values outside count in ``info["action_clipped"]``.

        NaN or inf raises ValueError naming the action (``names[j]`` for column ``j``) and, for a
        batch, the vehicle; nothing is counted or changed then.
        """
        peak = np.abs(u).max()
        if peak <= 1.0:  # the common case, in one reduction (False for NaN)
            return u
        if not math.isfinite(peak):
            i, j = (int(x[0]) for x in np.nonzero(~np.isfinite(u)))
            where = f" (vehicle {i})" if self.n > 1 else ""
            raise ValueError(
                f"action for {names[j]}{where} is {float(u[i, j])!r}: NaN or inf is not a valid command; actions "
                "must be finite values in [-1, 1] (check the policy output for NaNs)."
            )
        outside = np.abs(u) > 1.0
        self.n_clipped += outside.sum(axis=1)
        return np.clip(u, -1.0, 1.0)

    def advance(self, u_mg1: np.ndarray, u_mg2: np.ndarray) -> None:
        """Drive every vehicle's step ``k`` with actions already in [-1, 1] (mapped by :func:`sim_commands`);
        update SoC, fuel and the reward terms. Every vehicle must be inside its episode."""
        k = self.k
        if (k >= self.episode_steps).any() or not self.started.all():
            raise ValueError("advance() called for a vehicle outside its episode; reset it first.")
        flat = self.variant * self.n_steps + k
        np.take(self.speed_mps, flat, out=self._v)
        np.take(self.accel_mps2, flat, out=self._a)
        c1, c2 = sim_commands(np.asarray(u_mg1, dtype=np.float64), np.asarray(u_mg2, dtype=np.float64),
                              self.engine_on, self.mg1_start_threshold, self.mg1_min_load,
                              engine_hold(self.engine_on, self.engine_run_s, self.mg1_min_on_s))
        # each vehicle's row k in the per-sample tables (the braking SoC), for the ceiling and the SoC term
        rows = self._sample_rows() if self.braking_soc or self.charge_ceiling is not None else None
        if self.charge_ceiling is not None:  # no engine charging at the ceiling
            g2, seen, ceiling = self._ceiling_buf
            np.copyto(g2, c2)  # c2 is the caller's array (c1 is sim_commands' own): change a copy
            np.add(self.soc, self.braking_soc_k.reshape(-1)[rows], out=seen)
            np.add(self.soc_ref, self.charge_ceiling, out=ceiling)
            charge_guard(c1, g2, seen, ceiling, self.charge_blocked)
            c2 = g2
        soc_before = self.soc  # read by the kernel and the SoC term, then updated last
        self.sim.step(self._v, self._a, np.ascontiguousarray(c1), np.ascontiguousarray(c2, dtype=np.float64),
                      soc_before, self.out, check=False)
        o = self.out.buffer
        soc = o[_I_SOC]
        self.fuel_rate_sum_g_per_s += o[_I_FUEL]
        p_loss_w = o[_I_P_LOSS]
        if self.reward_includes_motor_losses:
            p_loss_w = p_loss_w + (o[_I_LOSS_MG1] + o[_I_LOSS_MG2] + o[_I_P_BRAKE])
        # An engine start (off before, on in this step; the first step counts, as in the simulator's
        # summary) burns start_fuel_g on top of the map, for no work: an engine loss of that fuel's
        # energy in this step, in P_loss and Loss_eng (docs/env.md, "Rewards").
        on = o[_I_MODE] >= MODE_SERIES
        start = on & ~self.engine_on
        track_engine(on, self.engine_on, self.engine_run_s)
        self.engine_starts += start
        start_loss_w = start * self._start_loss_w
        self.p_loss_kw[:] = (p_loss_w + start_loss_w) * 1e-3
        self.loss_eng_kw[:] = (o[_I_LOSS_ENG] + start_loss_w) * 1e-3
        seen_before, seen_after = soc_before, soc
        if self.braking_soc:  # the SoC term counts the charge a stop from the speed would bring back
            bs = self.braking_soc_k.reshape(-1)
            seen_before, seen_after = self._soc_seen
            np.add(soc_before, bs[rows], out=seen_before)
            np.add(soc, bs[rows + 1], out=seen_after)
        self.r_global[:], self.r_soc[:], self.r_engine[:] = step_reward_terms(
            self.p_loss_kw, self.loss_eng_kw, seen_before, seen_after, self.soc_ref, self.alpha, self.beta_low,
            self.soc_shaping, self.beta_high, o[_I_P_CHEM] * 1e-3, self.equivalence_factor)
        if self.mg1_start_cost:  # MG1 decides the series starts: its own reward sees their whole fuel
            self.r_local_mg1[:] = self.r_soc - self.alpha * 1e-3 * start_loss_w
        else:
            self.r_local_mg1[:] = self.r_soc
        if self.mg2_soc_term:  # MG2 can charge too (parallel load shifting): its reward sees the SoC term
            np.add(self.r_engine, self.r_soc, out=self.r_local_mg2)
        else:
            self.r_local_mg2[:] = self.r_engine
        self.prev_u[:, 0] = u_mg1
        self.prev_u[:, 1] = u_mg2
        self.k += 1
        if math.isfinite(soc.sum() + p_loss_w.sum()):  # one test for the common case
            self.soc[:] = soc
        else:  # never in normal operation: the simulator keeps the state finite
            ok = np.isfinite(soc) & np.isfinite(p_loss_w)
            self.soc[ok] = soc[ok]
            self.failed |= ~ok

    # -- outputs ---------------------------------------------------------------------------------

    def agent_rewards(self) -> tuple[np.ndarray, np.ndarray]:
        """The two agents' rewards of the last step (eq. 24): ``R_rel * r_global + r_local``."""
        shared = self.relevance_ratio * self.r_global
        return shared + self.r_local_mg1, shared + self.r_local_mg2

    def single_reward(self) -> np.ndarray:
        """The single-agent and joint reward of the last step (eq. 22): ``r_global + r_soc``."""
        return self.r_global + self.r_soc

    def _sample_rows(self) -> np.ndarray:
        """Each vehicle's row ``k`` (the instant before step ``k``) in the flattened per-sample tables
        (``table``, ``distance_km``, ``braking_soc_k``: ``n_steps + 1`` rows per variant)."""
        return self.variant * (self.n_steps + 1) + self.k

    def observe(self) -> np.ndarray:
        """Fresh float32 observations (N, obs_size) for the step each vehicle is about to drive."""
        rows = self._sample_rows()
        obs = self.table.reshape(-1, self.obs_size)[rows]
        soc = self.soc + self.braking_soc_k.reshape(-1)[rows] if self.braking_soc else self.soc
        self.layout.state_features(obs, soc, self.soc_ref, self.prev_u, self.engine_on)
        return obs

    @property
    def fuel_g(self) -> np.ndarray:
        """Fuel burnt since each vehicle's reset, g."""
        return self.fuel_rate_sum_g_per_s * self.dt_s

    def info_arrays(self, keys: Sequence[str] = INFO_KEYS) -> dict[str, np.ndarray]:
        """The info of the last step as float64 arrays (N,), zeros for step quantities after a reset.

        ``r_local`` is MG1's local term (the SoC term, plus the start cost with ``mg1_start_cost``); the
        two-agent views replace it for MG2.
        """
        o = self.out.buffer
        live = self.stepped
        out: dict[str, np.ndarray] = {}
        for key in keys:
            if key == "fuel_g":
                v = self.fuel_g
            elif key == "fuel_corrected_g":
                v = corrected_fuel_g(self.fuel_g, self.initial_soc, self.soc, self.vehicle)
            elif key == "soc":
                v = self.soc.copy()
            elif key == "p_loss_kw":
                v = self.p_loss_kw.copy()
            elif key == "loss_eng_kw":
                v = self.loss_eng_kw.copy()
            elif key == "r_global":
                v = self.r_global.copy()
            elif key == "r_local":
                v = self.r_local_mg1.copy()
            elif key == "action_clipped":
                v = self.n_clipped.astype(np.float64)
            elif key == "soc_initial":
                v = self.initial_soc.copy()
            elif key == "engine_starts":
                v = self.engine_starts.astype(np.float64)
            elif key == "fuel_total_g":
                v = self.fuel_g + self.engine_starts * self.vehicle.engine.start_fuel_g
            elif key == "distance_km":
                v = self.distance_km.reshape(-1)[self._sample_rows()]
            else:
                row, scale = _INFO_ROWS[key]
                v = o[row] * scale if scale != 1.0 else o[row].copy()
                if not live.all():
                    v[~live] = 0.0
            out[key] = v
        return out

    def info(self, i: int = 0) -> dict[str, float]:
        """The info dict (:data:`INFO_KEYS`, Python floats) of vehicle ``i``'s last step (the N = 1 views):
        :meth:`info_arrays` read at ``i``."""
        return {key: float(v[i]) for key, v in self.info_arrays().items()}

    def status_line(self, i: int = 0) -> str:
        """One line for ``render_mode="ansi"``."""
        k = int(self.k[i])
        v_kmh = (float(self.speed_mps[self.variant[i], k - 1]) if k > 0 else 0.0) * 3.6
        mode = MODE_NAMES[int(self.out.buffer[_I_MODE, i])] if self.stepped[i] else "-"
        return (f"t={k:5d}/{int(self.episode_steps[i])} s  v={v_kmh:6.1f} km/h  mode={mode:<8}  SoC={float(self.soc[i]):.4f}  "
                f"fuel={float(self.fuel_g[i]):8.2f} g  P_loss={float(self.p_loss_kw[i]):6.2f} kW  "
                f"clipped={int(self.n_clipped[i])}")


def action_array(who: str, action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """An action as a float64 array of ``shape``, or a ValueError naming ``who``, the shape and the dtype.

    Only real numbers are accepted (bool, complex, strings and objects are rejected)."""
    if type(action) is np.ndarray and action.shape == shape and action.dtype.kind == "f":
        return action.astype(np.float64, copy=False)
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise ValueError(
            f"action for {who} must be a numeric array (real dtype) of shape {shape}, got {type(action).__name__} "
            f"{action!r} (dtype {arr.dtype}); pass e.g. np.zeros({shape}, dtype=np.float32) with values in [-1, 1]."
        )
    if arr.shape != shape:
        raise ValueError(
            f"action for {who}: expected shape {shape}, got {arr.shape}; pass e.g. "
            f"np.zeros({shape}, dtype=np.float32) with values in [-1, 1]."
        )
    return arr.astype(np.float64)


def joint_commands(core: BatchedCore, u: np.ndarray, action: Any, shape: tuple[int, ...], who: str,
                   names: Sequence[str]) -> np.ndarray:
    """The two commands of every vehicle in ``u`` (N, 2) from ``action`` (of ``shape``), checked and clipped
    (``names`` name the two columns in errors); the joint env, its vector env and the batched views."""
    u[:] = action_array(who, action, shape).reshape(u.shape)
    return core.check_actions(u, names)


def single_commands(core: BatchedCore, u: np.ndarray, action: Any, shape: tuple[int, ...], who: str,
                    u_mg2: float, name: str) -> np.ndarray:
    """``u_mg1`` of every vehicle from ``action`` (checked and clipped; ``name`` in errors) with MG2's fixed
    command ``u_mg2``, in ``u`` (N, 2): the single-agent env, its vector env and the batched view."""
    u[:, 0] = action_array(who, action, shape).reshape(-1)
    u[:, 1] = u_mg2
    u[:, :1] = core.check_actions(u[:, :1], (name,))
    return u
