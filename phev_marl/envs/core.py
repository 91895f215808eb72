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
from phev_marl.envs import core_step as _cs
from phev_marl.envs.core_step import (INFO_KEYS, advance_batch, bound_overload, finish_batch, info_from_row, observe_batch,
                                      prepare_batch)
from phev_marl.envs.cycle_mix import LEARNING_ORDERS, ORDER_INDEX, cycle_mix
from phev_marl.envs.observation import ObservationLayout
from phev_marl.envs.options import EnvArgumentError, EnvOptions, make_options
from phev_marl.envs.rules import DrivingRules
from phev_marl.sim.kernel import FIELD_INDEX, MODE_NAMES, PARALLEL_THRESHOLD, S_ENG_OPERATING_TEMP_C, step_batch
from phev_marl.sim.core import Simulator, StepOutput
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import Vehicle
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["AGENTS", "INFO_KEYS", "BatchedCore", "EnvArguments", "check_env_arguments", "load_generator_states",
           "vehicle_seeds"]

AGENTS: tuple[str, str] = ("mg1", "mg2")
"""Agent names: ``mg1`` commands the generator MG1, ``mg2`` the traction motor MG2."""

# INFO_KEYS (imported above): the keys of every ``info`` dict, at reset and at every step; every value is a
# Python float (one vehicle) or a float array (a batch). core_step defines them: it writes them.

_I_MODE = FIELD_INDEX["mode"]
_INFO_COLUMN = {key: _cs.S_INFO + j for j, key in enumerate(INFO_KEYS)}
_N_INTS, _N_FLAGS = len(_cs.INT_COLUMNS), len(_cs.FLAG_COLUMNS)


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



def load_generator_states(generators: Sequence[np.random.Generator], states: Sequence[dict[str, Any]]) -> None:
    """Put the bit-generator ``states`` (``Generator.bit_generator.state`` dicts) back into ``generators``,
    in order: what a view's ``load_episode_state`` does with the states its ``episode_state`` saved.

    Raises:
        ValueError: another number of states, or a state of another bit generator, naming it.
    """
    if len(states) != len(generators):
        raise ValueError(f"episode state entry 'rngs': expected {len(generators)} generator states (one per "
                         f"vehicle), got {len(states)}; load a state of the same env.")
    for i, (g, st) in enumerate(zip(generators, states)):
        kind = type(g.bit_generator).__name__
        if not isinstance(st, dict) or st.get("bit_generator") != kind:
            raise ValueError(f"episode state entry 'rngs[{i}]': expected a {kind} state, got "
                             f"{st.get('bit_generator') if isinstance(st, dict) else type(st).__name__!r}.")
        g.bit_generator.state = st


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
        """The driving rules from actions to commands; their state arrays are views of the core's state."""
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
        # The per-sample tables, one row each of `cyc` (core_step.CYCLE_ROWS): sample k of variant j at
        # column j * (steps + 1) + k; the attributes are views of it.
        self._cyc = np.zeros((len(_cs.CYCLE_ROWS), n_variants * (steps + 1)))
        self.t_dem_nm = np.zeros((n_variants, steps))
        self.table = np.zeros((n_variants, steps + 1, self.obs_size), dtype=np.float32)
        # Per-vehicle episode state (set by reset), packed for the compiled step (core_step: one row per
        # vehicle); the state attributes are views of their columns (_bind_views).
        self._fs = np.zeros((n, _cs.N_FLOAT))
        self._ints = np.zeros((n, len(_cs.INT_COLUMNS)), dtype=np.int64)
        self._flags = np.zeros((n, len(_cs.FLAG_COLUMNS)), dtype=bool)
        self.out = StepOutput(n)
        self._scratch = np.zeros((5, n))
        self._u = np.zeros((n, 2))
        self._obs = np.zeros((n, self.obs_size), dtype=np.float32)
        self._all = np.arange(n, dtype=np.int64)
        self._ocv_varies = bat.open_circuit_voltage_curve is not None
        eng = self.vehicle.engine
        self._start_loss_w = float(eng.start_fuel_g * eng.fuel_lhv_j_per_g / self.vehicle.dt_s)
        idx = self.layout.index
        rules = self.rules
        params = {
            "mg1_start_threshold": rules.mg1_start_threshold, "mg1_min_load": rules.mg1_min_load,
            "mg1_min_on_s": rules.mg1_min_on_s, "has_ceiling": rules.charge_ceiling is not None,
            "charge_ceiling": rules.charge_ceiling or 0.0, "braking_soc": self.braking_soc,
            "alpha": self.alpha, "beta_low": self.beta_low, "beta_high": self.beta_high,
            "soc_shaping": self.soc_shaping, "equivalence_factor": self.equivalence_factor,
            "motor_losses": self.reward_includes_motor_losses, "mg1_start_cost": self.mg1_start_cost,
            "mg2_soc_term": self.mg2_soc_term, "relevance_ratio": self.relevance_ratio,
            "start_loss_w": self._start_loss_w, "dt_s": self.dt_s, "start_fuel_g": eng.start_fuel_g,
            "stride": steps + 1, "i_soc": idx.get("soc", -1), "i_prev": idx.get("prev_actions", -1),
            "i_engine": idx.get("engine_on", -1), "i_agent": idx.get("agent_id", -1),
            "i_own": idx.get("own_prev_action", -1), "ocv_varies": self._ocv_varies,
            "capacity_c": bat.capacity_c, "ocv_v": bat.open_circuit_voltage_v,
            "fuel_per_j": self.vehicle.charge_equivalent_efficiency * eng.fuel_lhv_j_per_g,
        }
        self._prm = np.array([float(params[name]) for name in _cs.PARAMS])
        self._bind_views()
        for j, template in fixed.items():
            self._build_variant(j, template)
        self.episode_steps[:] = self.variant_steps[0]
        self.soc[:] = self.initial_soc[:] = self.soc_ref[:] = self.initial_soc_range[0]
        # Each vehicle's generator state just before its latest reset drew from it: a trainer that
        # restores these and resets again replays the same episodes (phev_marl.train.trainer, resume).
        self.rng_state_at_reset: list[dict[str, Any] | None] = [None] * n

    def _bind_views(self) -> None:
        """The attributes that are views of the packed arrays (again after a copy or unpickling, which
        copy views apart from their base)."""
        n, steps = self.n, self.n_steps
        per_variant = self._cyc.reshape(len(_cs.CYCLE_ROWS), -1, steps + 1)
        self.speed_mps = per_variant[_cs.C_SPEED, :, :steps]
        self.accel_mps2 = per_variant[_cs.C_ACCEL, :, :steps]
        self.distance_km = per_variant[_cs.C_DIST]  # distance driven before step k, km
        # With braking_soc or charge_ceiling: the SoC a stop from sample k's speed returns (what the SoC
        # term and feature add; what the ceiling counts).
        self.braking_soc_k = per_variant[_cs.C_BRAKE]
        self._table_rows = self.table.reshape(-1, self.obs_size)
        fs, ints, flags = self._fs, self._ints, self._flags
        self.variant = ints[:, _cs.K_VAR]
        self.k = ints[:, _cs.K_K]
        self.episode_steps = ints[:, _cs.K_EP]  # of each one's cycle
        self.started = flags[:, _cs.B_STARTED]
        self.soc = fs[:, _cs.S_SOC]
        self.initial_soc = fs[:, _cs.S_SOC0]
        self.soc_ref = fs[:, _cs.S_REF]
        self.fuel_rate_sum_g_per_s = fs[:, _cs.S_FUEL]
        self.n_clipped = ints[:, _cs.K_CLIP]
        self.prev_u = fs[:, _cs.S_U1:_cs.S_U2 + 1]
        self.failed = flags[:, _cs.B_FAILED]
        # The rules' state is the core's: the compiled step updates it.
        self.rules.engine_on = self.engine_on = flags[:, _cs.B_ENGINE]  # the engine ran in the last step
        self.rules.blocked = flags[:, _cs.B_BLOCKED]
        self.rules.run_s = ints[:, _cs.K_RUN]
        self.engine_starts = ints[:, _cs.K_STARTS]
        self.r_global = fs[:, _cs.S_RG]
        self.r_soc = fs[:, _cs.S_RSOC]
        self.r_local_mg1 = fs[:, _cs.S_RL1]  # MG1's local term: r_soc, plus the start's loss with mg1_start_cost
        self.r_engine = fs[:, _cs.S_RENG]
        self.r_local_mg2 = fs[:, _cs.S_RL2]
        self.p_loss_kw = fs[:, _cs.S_PLOSS]
        self.loss_eng_kw = fs[:, _cs.S_LENG]
        # The kernel's buffer as the kernel loop takes it (kernel.step_batch: one vehicle's is the first
        # column of a two-column buffer); a copied buffer is put back into that layout.
        buf = self.out.buffer
        if not (buf.flags.f_contiguous if n > 1 else (buf.base is not None and buf.base.shape == (2, buf.shape[0]))):
            fresh = StepOutput(n)
            fresh.buffer[:] = buf
            self.out = fresh
            buf = fresh.buffer
        self._kout = buf.base.T if n == 1 else buf
        # the warm engine's temperature (no thermal state), as kernel.step_batch passes it
        self._warm = self.sim.kp.sc[S_ENG_OPERATING_TEMP_C:S_ENG_OPERATING_TEMP_C + 1]
        kp = self.sim.kp
        self._step_args = (kp.sc, kp.tab, kp.idx, self._warm, self._kout, self._cyc, self._table_rows, self._fs,
                           self._ints, self._flags, self._prm)
        # What last_step reads each step of an N = 1 view, bound once: vehicle 0's rows, and the int and
        # flag state as memoryviews (an element read is a Python int or bool, without a numpy scalar).
        self._fs0, self._obs0 = fs[0], self._obs[0]
        self._ints_mv = memoryview(ints).cast("B").cast("q")
        self._flags_mv = memoryview(flags).cast("B").cast("?")
        # The compiled step for the core's own commands `_u` (the views write their actions there).
        self._advance_own = (bound_overload(advance_batch, (*self._step_args, self._u, 0, self._scratch, self._obs))
                             if n < PARALLEL_THRESHOLD else None)

    _UNPICKLED: tuple[str, ...] = ("_ints_mv", "_flags_mv", "_advance_own")
    """Attributes rebuilt by :meth:`_bind_views` rather than pickled (memoryviews cannot be)."""

    def __getstate__(self) -> dict[str, Any]:
        return {key: value for key, value in self.__dict__.items() if key not in self._UNPICKLED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # -- state ----------------------------------------------------------------------------------

    _STATE_ARRAYS: tuple[tuple[str, str], ...] = (("fs", "_fs"), ("ints", "_ints"), ("flags", "_flags"))

    def state_dict(self) -> dict[str, Any]:
        """Every vehicle's episode state, to continue it later (:meth:`load_state_dict`): copies of the
        packed state arrays (``fs``, ``ints``, ``flags``: :mod:`~phev_marl.envs.core_step`'s columns,
        which hold each vehicle's cycle variant, step, SoC, target, the rules' state, the last rewards
        and info), the last kernel outputs (``kernel_out``, which the info is read from) and each
        vehicle's generator state before its latest reset (``rng_state_at_reset``). The generators
        themselves belong to the views (they seed them). Plain numpy arrays and Python values.

        Example:
            >>> import numpy as np
            >>> core = BatchedCore(2, cycle="udds")
            >>> core.reset(np.arange(2), [np.random.default_rng(i) for i in range(2)])
            >>> core.advance(np.zeros(2), np.ones(2))
            >>> other = BatchedCore(2, cycle="udds")
            >>> other.load_state_dict(core.state_dict())
            >>> other.k.tolist(), bool(np.array_equal(other.soc, core.soc))
            ([1, 1], True)
        """
        state: dict[str, Any] = {name: getattr(self, attr).copy() for name, attr in self._STATE_ARRAYS}
        state["kernel_out"] = self.out.buffer.copy()
        state["rng_state_at_reset"] = list(self.rng_state_at_reset)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put back the episode state :meth:`state_dict` returned (of a core with the same options,
        vehicle and ``num_envs``); the cycle variants it refers to are built first. The arrays are
        copied into the core's own (the attributes stay views of them).

        Raises:
            ValueError: an entry is missing or of another shape or type (a state of another env),
                naming it.
        """
        arrays = [(name, attr, getattr(self, attr)) for name, attr in self._STATE_ARRAYS]
        arrays.append(("kernel_out", "", self.out.buffer))
        for name, _, own in arrays:
            value = np.asarray(state[name]) if name in state else None
            if value is None or value.shape != own.shape or value.dtype != own.dtype:
                got = "nothing" if value is None else f"{value.dtype} {value.shape}"
                raise ValueError(f"env state entry {name!r}: expected {own.dtype} {own.shape} (an env of {self.n} "
                                 f"vehicles with these options), got {got}; load a state of the same env.")
        at_reset = state.get("rng_state_at_reset")
        if not isinstance(at_reset, (list, tuple)) or len(at_reset) != self.n:
            raise ValueError(f"env state entry 'rng_state_at_reset': expected a list of {self.n} generator states, "
                             f"got {type(at_reset).__name__}; load a state of the same env.")
        variants = np.asarray(state["ints"])[:, _cs.K_VAR]
        if variants.min() < 0 or variants.max() >= len(self.cycles):
            raise ValueError(f"env state entry 'ints': cycle variants {sorted(set(variants.tolist()))} outside this "
                             f"env's 0..{len(self.cycles) - 1}; load a state of the same env.")
        for j in sorted(set(variants.tolist())):
            if self.cycles[j] is None:  # a phase order of the learning cycle not drawn yet here
                self._build_variant(j, _cycles.learning_cycle_for_order(self._order_of(j)))
        for name, _, own in arrays:
            own[...] = np.asarray(state[name])
        self.rng_state_at_reset = list(at_reset)

    def _order_of(self, j: int) -> tuple[int, ...]:
        """The phase order of variant ``j`` of a reshuffled learning-cycle entry."""
        e = max(i for i, first in enumerate(self._entry_first) if first <= j)
        if self._entries[e] is not None:
            raise ValueError(f"cycle variant {j} is a fixed cycle; it has no phase order.")
        return LEARNING_ORDERS[j - self._entry_first[e]]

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
        self._fs[idx, _cs.S_RG:_cs.S_RS + 1] = 0.0  # the reward terms, the step's losses and the rewards
        observe_batch(self._kout, self._cyc, self._table_rows, self._fs, self._ints, self._flags, self._prm,
                      self._obs, idx)
        if self._ocv_varies:
            self._fs[:, _cs.I_FUEL_CORR] = corrected_fuel_g(self.fuel_g, self.initial_soc, self.soc, self.vehicle)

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
        batch, the vehicle; nothing is counted or changed then. (:meth:`drive` does the same check in
        its compiled step.)
        """
        peak = np.abs(u).max()
        if peak <= 1.0:  # the common case, in one reduction (False for NaN)
            return u
        if not math.isfinite(peak):
            i, j = (int(x[0]) for x in np.nonzero(~np.isfinite(u)))
            raise self._action_error(names, i, j, float(u[i, j]))
        outside = np.abs(u) > 1.0
        self.n_clipped += outside.sum(axis=1)
        return np.clip(u, -1.0, 1.0)

    def _action_error(self, names: Sequence[str], i: int, j: int, value: float) -> ValueError:
        where = f" (vehicle {i})" if self.n > 1 else ""
        return ValueError(
            f"action for {names[j]}{where} is {value!r}: NaN or inf is not a valid command; actions "
            "must be finite values in [-1, 1] (check the policy output for NaNs)."
        )

    def advance(self, u_mg1: np.ndarray, u_mg2: np.ndarray) -> None:
        """Drive every vehicle's step ``k`` with actions already in [-1, 1] (mapped by the driving rules,
        :class:`~phev_marl.envs.rules.DrivingRules`); update SoC, fuel, the reward terms, the rewards, the
        observation and the info. Every vehicle must be inside its episode."""
        u = self._u
        u[:, 0] = u_mg1
        u[:, 1] = u_mg2
        self.drive(u)

    def drive(self, u: np.ndarray, names: Sequence[str] = (), checked: int = 0) -> None:
        """:meth:`advance` with the actions ``u`` (N, 2) float64 (C-ordered), of which the first ``checked``
        columns are checked and clipped in place as :meth:`check_actions` does (``names`` name them in
        errors): one compiled call (:func:`phev_marl.envs.core_step.advance_batch`).

        Raises:
            ValueError: a NaN or inf action (naming it), or a vehicle outside its episode; nothing is
                changed then.
        """
        if u is self._u and self._advance_own is not None:
            code = self._advance_own(*self._step_args, u, checked, self._scratch, self._obs)
        elif self.n < PARALLEL_THRESHOLD:
            code = advance_batch(*self._step_args, u, checked, self._scratch, self._obs)
        else:  # the same three parts, with the kernel's parallel loop (compiled only where it runs)
            code = prepare_batch(self._cyc, self._fs, self._ints, self._flags, self._prm, u, checked, self._scratch)
            if not code:
                s = self._scratch
                step_batch(self.sim.kp, s[0], s[1], s[2], s[3], s[4], self._kout)
                finish_batch(self._kout, self._cyc, self._table_rows, self._fs, self._ints, self._flags, self._prm,
                             u, s, self._obs)
        if code:
            if code == _cs.ADVANCE_OUTSIDE_EPISODE:
                raise ValueError("advance() called for a vehicle outside its episode; reset it first.")
            i, j = divmod(code - 2, 2)
            raise self._action_error(names, i, j, float(u[i, j]))
        if self._ocv_varies:
            self._fs[:, _cs.I_FUEL_CORR] = corrected_fuel_g(self.fuel_g, self.initial_soc, self.soc, self.vehicle)

    # -- outputs ---------------------------------------------------------------------------------

    def agent_rewards(self) -> tuple[np.ndarray, np.ndarray]:
        """The two agents' rewards of the last step (eq. 24): ``R_rel * r_global + r_local``."""
        return self._fs[:, _cs.S_R1].copy(), self._fs[:, _cs.S_R2].copy()

    def single_reward(self) -> np.ndarray:
        """The single-agent and joint reward of the last step (eq. 22): ``r_global + r_soc``."""
        return self._fs[:, _cs.S_RS].copy()

    def _sample_rows(self) -> np.ndarray:
        """Each vehicle's row ``k`` (the instant before step ``k``) in the flattened per-sample tables
        (``table``, ``distance_km``, ``braking_soc_k``: ``n_steps + 1`` rows per variant)."""
        return self.variant * (self.n_steps + 1) + self.k

    def observe(self) -> np.ndarray:
        """Fresh float32 observations (N, obs_size) for the step each vehicle is about to drive."""
        observe_batch(self._kout, self._cyc, self._table_rows, self._fs, self._ints, self._flags, self._prm,
                      self._obs, self._all)
        return self._obs.copy()

    def last_step(self, i: int = 0) -> tuple[np.ndarray, dict[str, float], list[float], bool, bool]:
        """Vehicle ``i`` after its last :meth:`drive` (the N = 1 views, in one read): its observation (a
        fresh float32 array), its info dict, its rewards ``[r_mg1, r_mg2, r_single, r_local_mg2]``, failed
        (terminated) and truncated."""
        if i == 0:
            row, obs = self._fs0.tolist(), self._obs0.copy()
        else:
            row, obs = self._fs[i].tolist(), self._obs[i].copy()
        failed = self._flags_mv[i * _N_FLAGS + _cs.B_FAILED]
        ints, at = self._ints_mv, i * _N_INTS
        return (obs, info_from_row(row), [row[_cs.S_R1], row[_cs.S_R2], row[_cs.S_RS], row[_cs.S_RL2]], failed,
                ints[at + _cs.K_K] >= ints[at + _cs.K_EP] and not failed)

    def running(self, i: int = 0) -> bool:
        """Vehicle ``i`` is inside an episode: reset, not failed, its cycle's last step not yet driven
        (``started[i] and not done[i]``, read without numpy scalars: the N = 1 views check it every step)."""
        flags, ints, b, at = self._flags_mv, self._ints_mv, i * _N_FLAGS, i * _N_INTS
        return flags[b + _cs.B_STARTED] and not flags[b + _cs.B_FAILED] and ints[at + _cs.K_K] < ints[at + _cs.K_EP]

    @property
    def fuel_g(self) -> np.ndarray:
        """Fuel burnt since each vehicle's reset, g."""
        return self.fuel_rate_sum_g_per_s * self.dt_s

    def info_arrays(self, keys: Sequence[str] = INFO_KEYS) -> dict[str, np.ndarray]:
        """The info of the last step as float64 arrays (N,), zeros for step quantities after a reset.

        ``r_local`` is MG1's local term (the SoC term, plus the start cost with ``mg1_start_cost``); the
        two-agent views replace it for MG2.
        """
        fs = self._fs
        return {key: fs[:, _INFO_COLUMN[key]].copy() for key in keys}

    def info(self, i: int = 0) -> dict[str, float]:
        """The info dict (:data:`INFO_KEYS`, Python floats) of vehicle ``i``'s last step (the N = 1 views):
        :meth:`info_arrays` read at ``i``."""
        return info_from_row(self._fs[i].tolist())

    def status_line(self, i: int = 0) -> str:
        """One line for ``render_mode="ansi"``."""
        k = int(self.k[i])
        v_kmh = (float(self.speed_mps[self.variant[i], k - 1]) if k > 0 else 0.0) * 3.6
        mode = MODE_NAMES[int(self.out.buffer[_I_MODE, i])] if self.stepped[i] else "-"
        return (f"t={k:5d}/{int(self.episode_steps[i])} s  v={v_kmh:6.1f} km/h  mode={mode:<8}  SoC={float(self.soc[i]):.4f}  "
                f"fuel={float(self.fuel_g[i]):8.2f} g  P_loss={float(self.p_loss_kw[i]):6.2f} kW  "
                f"clipped={int(self.n_clipped[i])}")

