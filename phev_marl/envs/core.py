"""The one env core: N vehicles in one :class:`~phev_marl.sim.Simulator`, with observations, rewards and info.

:class:`BatchedCore` holds what every view of the env shares: the cycle's precomputed demand and
observation table, the per-vehicle episode state, one kernel call per step for all N vehicles, the
driving rules (:class:`~phev_marl.envs.rules.DrivingRules`), the rewards
(:func:`phev_marl.envs.rewards.step_reward_terms`) and the info. Its options are an
:class:`~phev_marl.envs.options.EnvOptions` (or a preset name and overrides). The PettingZoo env and
the Gymnasium envs are its N = 1 views; the batched TorchRL env (:mod:`phev_marl.envs.torchrl_env`)
and the Gymnasium vector envs its N-vehicle views. The physics is the simulator's (:mod:`phev_marl.sim`).

Each vehicle has its own episode: its own cycle (with a cycle mix, one entry of the mix drawn at
each of its resets; the learning cycle with its phase order reshuffled at each reset), its own
initial SoC (fixed, or uniform in a range) and its own random stream. Every cycle variant (a phase
order, or a cycle of the mix) has one row of the demand and observation table, padded to the longest
variant; each vehicle's episode ends after its own variant's steps. A batched view seeded with
``seed`` gives vehicle ``i`` the stream of a single env reset with ``seed=vehicle_seeds(seed, N)[i]``,
so N separate envs reproduce a batch exactly.

Example:
    >>> import numpy as np
    >>> core = BatchedCore(3, preset="paper", cycle="udds")
    >>> core.reset(np.arange(3), [np.random.default_rng(i) for i in range(3)])
    >>> core.advance(np.zeros(3), np.ones(3))  # a_mg1 = 0: MG1 at half load, the engine charges at a standstill
    >>> core.k.tolist(), bool(np.all(core.soc > core.initial_soc))
    ([1, 1, 1], True)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._validate import number as finite_number  # the project's one number validator
from phev_marl.envs.cycle_mix import LEARNING_ORDERS, ORDER_INDEX, cycle_mix
from phev_marl.envs.observation import ObservationLayout
from phev_marl.envs.options import EnvArgumentError, EnvOptions, make_options
from phev_marl.envs.rewards import step_reward_terms
from phev_marl.envs.rules import DrivingRules
from phev_marl.sim.kernel import FIELD_INDEX, MODE_NAMES, MODE_SERIES
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import RPM_PER_RAD_PER_S, Vehicle
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["AGENTS", "INFO_KEYS", "BatchedCore", "EnvArguments", "check_env_arguments", "vehicle_seeds"]

AGENTS: tuple[str, str] = ("mg1", "mg2")
"""Agent names: ``mg1`` commands the generator MG1, ``mg2`` the traction motor MG2."""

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



@dataclasses.dataclass(frozen=True)
class EnvArguments:
    """An env's options bound to its vehicle (what :func:`check_env_arguments` returns)."""

    options: EnvOptions
    vehicle: Vehicle
    initial_soc_range: tuple[float, float]
    layout: ObservationLayout


def check_env_arguments(options: EnvOptions, vehicle: Vehicle | str | None = None,
                        soc_window: Sequence[float] | None = None) -> EnvArguments:
    """The options checked against the vehicle (every view, and the training config before any work):
    the vehicle and its SoC window, the initial SoC and target inside it, the observation's scaling.

    Raises:
        EnvArgumentError: (a ``ValueError``) naming the option, what was expected and the fix.
    """
    def arg(name: str, fn: Any, *a: Any) -> Any:
        try:
            return fn(*a)
        except EnvArgumentError:
            raise
        except ValueError as exc:
            raise EnvArgumentError(name, str(exc)) from None

    veh = arg("vehicle", _resolve_vehicle, vehicle, soc_window)
    bat = veh.battery
    if options.soc_ref is not None:
        arg("soc_ref", bat.check_soc, "soc_ref", options.soc_ref)
    soc_key = "initial_soc" if options.initial_soc_range is None else "initial_soc_range"
    soc_range = arg(soc_key, _resolve_initial_soc, options.initial_soc_spec(), bat)
    layout = arg("observation", ObservationLayout, options.observation, veh)
    return EnvArguments(options=options, vehicle=veh, initial_soc_range=soc_range, layout=layout)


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

    def __init__(self, num_envs: int = 1, options: EnvOptions | None = None, *, preset: str | None = None,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 **overrides: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
        self.n = n = int(num_envs)
        opts = make_options(options, preset, **overrides)
        args = check_env_arguments(opts, vehicle, soc_window)
        self.options = opts
        """The env's options (:class:`~phev_marl.envs.options.EnvOptions`)."""
        self.vehicle = args.vehicle
        bat = self.vehicle.battery
        self.soc_min, self.soc_max = float(bat.soc_min), float(bat.soc_max)
        self.soc_shaping, self.alpha, self.beta_low = opts.soc_shaping, opts.alpha, opts.beta_low
        self.relevance_ratio = opts.relevance_ratio
        self.reward_includes_motor_losses = opts.reward_includes_motor_losses
        self.soc_ref_fixed: float | None = opts.soc_ref
        self.initial_soc_range = args.initial_soc_range
        self.layout = args.layout
        self.beta_high = opts.beta_high
        self.mg1_start_cost = opts.mg1_start_cost
        self.equivalence_factor = opts.equivalence_factor
        self.mg2_soc_term = opts.mg2_soc_term
        self.braking_soc = opts.braking_soc
        self.soc_ref_offset = opts.soc_ref_offset
        self.charge_ceiling = opts.env_charge_ceiling
        """The ceiling this env applies (``charge_ceiling`` with ``charge_ceiling_in_training``), or None."""
        self.rules = DrivingRules.from_options(n, opts, self.charge_ceiling)
        """The driving rules from actions to commands, with their per-vehicle state (the engine's, the ceiling's)."""
        self.observation = self.layout.names
        self.obs_size = self.layout.size
        self.t_ref_nm = self.layout.t_ref_nm

        # Cycle variants: per entry of the mix, the 24 phase orders of the reshuffled learning cycle
        # (built at their first draw) or the one fixed cycle (built here).
        entries = cycle_mix(opts.cycle)
        self._entry_first: list[int] = []  # the entry's first variant index
        fixed: dict[int, _cycles.DriveCycle] = {}
        n_variants = 0
        for entry in entries:
            self._entry_first.append(n_variants)
            if entry is None:
                n_variants += len(LEARNING_ORDERS)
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
        self.engine_on = self.rules.engine_on  # the engine ran in the last step (the rules' state)
        self.engine_starts = np.zeros(n, dtype=np.int64)
        self._seen = np.zeros(n)  # with a ceiling: the SoC plus a stop's return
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
                j += ORDER_INDEX[order]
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
        self.rules.reset(idx)
        self.engine_starts[idx] = 0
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
        # each vehicle's row k in the per-sample tables (the braking SoC), for the ceiling and the SoC term
        rows = self._sample_rows() if self.braking_soc or self.charge_ceiling is not None else None
        seen = None
        if self.charge_ceiling is not None:  # the ceiling counts what a stop from the speed returns
            seen = np.add(self.soc, self.braking_soc_k.reshape(-1)[rows], out=self._seen)
        c1, c2 = self.rules.commands(np.asarray(u_mg1, dtype=np.float64), np.asarray(u_mg2, dtype=np.float64),
                                     seen, self.soc_ref)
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
        start = self.rules.track(on)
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

