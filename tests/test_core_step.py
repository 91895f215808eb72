"""The env core's compiled step equals the numpy definitions it compiles, bit for bit.

``BatchedCore`` drives through :func:`phev_marl.envs.core_step.advance_batch`. The reference below
composes the numpy-only definitions that the learned controllers and exported policies use
(``DrivingRules``, ``rewards.step_reward_terms``, ``ObservationLayout.state_features``,
``metrics.corrected_fuel_g``) around the same ``Simulator.step``, on a second core with the same seeds,
and every step's observation, rewards, reward terms, info and state must be equal, over random
actions (clipped ones included), resets at each vehicle's episode end, every preset and the options
that change the rules, the rewards or the observation, and the three shipped vehicles.
"""

from __future__ import annotations

import numpy as np
import pytest

from phev_marl import cycles
from phev_marl.envs.core import INFO_KEYS, BatchedCore
from phev_marl.envs.rewards import step_reward_terms
from phev_marl.envs.rules import DrivingRules
from phev_marl.sim.kernel import FIELD_INDEX, MODE_SERIES, PARALLEL_THRESHOLD
from phev_marl.sim.metrics import corrected_fuel_g
from phev_marl.sim.params import RPM_PER_RAD_PER_S

F = FIELD_INDEX
STEP_ROWS = {  # info key -> (kernel row, scale)
    "loss_batt_kw": (F["loss_batt_w"], 1e-3), "mode": (F["mode"], 1.0), "t_dem_nm": (F["t_dem_nm"], 1.0),
    "wheel_power_kw": (F["p_wheel_w"], 1e-3), "shortfall_nm": (F["shortfall_nm"], 1.0),
    "eng_speed_rpm": (F["eng_speed_rad_per_s"], RPM_PER_RAD_PER_S), "eng_torque_nm": (F["eng_torque_nm"], 1.0),
    "mg1_torque_nm": (F["mg1_torque_nm"], 1.0), "mg2_torque_nm": (F["mg2_torque_nm"], 1.0),
    "battery_power_kw": (F["p_batt_w"], 1e-3),
}
SEGMENT = cycles.load("udds").segment(0, 70)
MIX = [SEGMENT, cycles.load("us06").segment(40, 95)]
ALL_FEATURES = ["t_dem", "soc", "speed", "accel", "prev_actions", "progress", "engine_on", "agent_id",
                "own_prev_action"]


class Reference:
    """The env step composed of the numpy definitions, on a core's state (its own rules instance)."""

    def __init__(self, core: BatchedCore) -> None:
        self.core = core
        self.rules = DrivingRules.from_options(core.n, core.options, core.charge_ceiling)
        self.start_loss_w = core._start_loss_w

    def reset(self, idx, rngs) -> None:
        self.core.reset(idx, rngs)
        self.rules.reset(np.asarray(idx))

    def advance(self, u_mg1: np.ndarray, u_mg2: np.ndarray) -> dict[str, np.ndarray]:
        c = self.core
        rows = c.variant * (c.n_steps + 1) + c.k
        v, a = c.speed_mps[c.variant, c.k].copy(), c.accel_mps2[c.variant, c.k].copy()
        bs = c.braking_soc_k.reshape(-1)
        seen = c.soc + bs[rows] if c.charge_ceiling is not None else None
        c1, c2 = self.rules.commands(u_mg1.astype(np.float64), u_mg2.astype(np.float64), seen, c.soc_ref)
        soc_before = c.soc.copy()
        o = c.sim.step(v, a, np.ascontiguousarray(c1), np.ascontiguousarray(c2, dtype=np.float64), soc_before,
                       c.out, check=False).buffer
        soc = o[F["soc"]].copy()
        c.fuel_rate_sum_g_per_s += o[F["fuel_rate_g_per_s"]]
        p_loss_w = o[F["p_loss_w"]]
        if c.reward_includes_motor_losses:
            p_loss_w = p_loss_w + (o[F["loss_mg1_w"]] + o[F["loss_mg2_w"]] + o[F["p_brake_w"]])
        start = self.rules.track(o[F["mode"]] >= MODE_SERIES)
        c.engine_starts += start
        start_loss_w = start * self.start_loss_w
        c.p_loss_kw[:] = (p_loss_w + start_loss_w) * 1e-3
        c.loss_eng_kw[:] = (o[F["loss_eng_w"]] + start_loss_w) * 1e-3
        before, after = soc_before, soc
        if c.braking_soc:
            before, after = soc_before + bs[rows], soc + bs[rows + 1]
        r_global, r_soc, r_engine = step_reward_terms(
            c.p_loss_kw, c.loss_eng_kw, before, after, c.soc_ref, c.alpha, c.beta_low, c.soc_shaping, c.beta_high,
            o[F["p_batt_internal_w"]] * 1e-3, c.equivalence_factor)
        c.r_global[:], c.r_soc[:], c.r_engine[:] = r_global, r_soc, r_engine
        c.r_local_mg1[:] = r_soc - c.alpha * 1e-3 * start_loss_w if c.mg1_start_cost else r_soc
        c.r_local_mg2[:] = r_engine + r_soc if c.mg2_soc_term else r_engine
        c.prev_u[:, 0], c.prev_u[:, 1] = u_mg1, u_mg2
        c.k += 1
        ok = np.isfinite(soc) & np.isfinite(p_loss_w)
        c.soc[ok] = soc[ok]
        c.failed |= ~ok
        shared = c.relevance_ratio * c.r_global
        return {"mg1": shared + c.r_local_mg1, "mg2": shared + c.r_local_mg2, "single": c.r_global + c.r_soc}

    def observe(self) -> np.ndarray:
        c = self.core
        rows = c.variant * (c.n_steps + 1) + c.k
        obs = c.table.reshape(-1, c.obs_size)[rows]
        soc = c.soc + c.braking_soc_k.reshape(-1)[rows] if c.braking_soc else c.soc
        c.layout.state_features(obs, soc, c.soc_ref, c.prev_u, self.rules.engine_on)
        return obs

    def info(self) -> dict[str, np.ndarray]:
        c = self.core
        fuel_g = c.fuel_rate_sum_g_per_s * c.dt_s
        live = c.k > 0
        out = {"fuel_g": fuel_g, "fuel_corrected_g": corrected_fuel_g(fuel_g, c.initial_soc, c.soc, c.vehicle),
               "soc": c.soc.copy(), "p_loss_kw": c.p_loss_kw.copy(), "loss_eng_kw": c.loss_eng_kw.copy(),
               "r_global": c.r_global.copy(), "r_local": c.r_local_mg1.copy(),
               "action_clipped": c.n_clipped.astype(np.float64), "soc_initial": c.initial_soc.copy(),
               "engine_starts": c.engine_starts.astype(np.float64),
               "fuel_total_g": fuel_g + c.engine_starts * c.vehicle.engine.start_fuel_g,
               "distance_km": c.distance_km.reshape(-1)[c.variant * (c.n_steps + 1) + c.k]}
        for key, (row, scale) in STEP_ROWS.items():
            v = c.out.buffer[row] * scale if scale != 1.0 else c.out.buffer[row].copy()
            v[~live] = 0.0
            out[key] = v
        return {key: out[key] for key in INFO_KEYS}


CASES = {
    "default": {},
    "paper": {"preset": "paper"},
    "default_all_features_braking_soc": {"observation": ALL_FEATURES, "braking_soc": True},
    "default_ceiling_in_training": {"charge_ceiling_in_training": True, "braking_soc": True},
    "default_start_cost_mg2_soc_term": {"mg1_start_cost": True, "mg2_soc_term": True, "relevance_ratio": 0.6},
    "default_soc_ref_offset_range": {"soc_ref_offset": 0.02, "initial_soc_range": (0.22, 0.34),
                                     "initial_soc": None},
    "default_no_hold_no_min_load": {"mg1_min_on_s": 0, "mg1_min_load": 0.0, "mg1_start_threshold": 0.02},
    "default_plain_losses_no_high": {"reward_includes_motor_losses": False, "beta_high": 0.0,
                                     "equivalence_factor": 1.0},
    "paper_shaping_fixed_ref": {"preset": "paper", "soc_shaping": 0.95, "soc_ref": 0.3,
                                "observation": ALL_FEATURES},
    "default_ocv_vehicle": {"vehicle": "immd_phev_ocv", "charge_ceiling_in_training": True},
    "paper_vehicle": {"vehicle": "immd_phev_paper", "preset": "paper"},
}


@pytest.mark.parametrize("case, n, steps", [(case, 3, 260) for case in CASES]
                         + [("default_all_features_braking_soc", PARALLEL_THRESHOLD + 5, 30)])
def test_compiled_step_equals_the_numpy_definitions(case: str, n: int, steps: int) -> None:
    """N = 3 over several episodes, and one batch on the kernel's parallel loop."""
    kw = dict(CASES[case])
    if kw.get("initial_soc", 0) is None:
        kw.pop("initial_soc")
    seed = 5
    core = BatchedCore(n, cycle=MIX, **kw)
    ref = Reference(BatchedCore(n, cycle=MIX, **kw))
    seeds = [seed + i for i in range(n)]
    rngs, ref_rngs = ([np.random.default_rng(s) for s in seeds] for _ in range(2))
    core.reset(np.arange(n), rngs)
    ref.reset(np.arange(n), ref_rngs)
    act = np.random.default_rng(1)
    names = ("a", "b")
    for step in range(steps):
        np.testing.assert_array_equal(core.observe(), ref.observe(), err_msg=f"observation before step {step}")
        info, ref_info = core.info_arrays(), ref.info()
        for key in INFO_KEYS:
            np.testing.assert_array_equal(info[key], ref_info[key], err_msg=f"info {key!r} before step {step}")
        # Saturated and clipped actions as well as inner ones; the engine's hysteresis and hold get exercised.
        u = act.uniform(-1.3, 1.3, (n, 2))
        u[act.random((n, 2)) < 0.2] = -1.0
        ref_u = ref.core.check_actions(u.copy(), names)
        core.drive(np.ascontiguousarray(u), names, 2)
        rewards = ref.advance(ref_u[:, 0], ref_u[:, 1])
        r1, r2 = core.agent_rewards()
        np.testing.assert_array_equal(r1, rewards["mg1"])
        np.testing.assert_array_equal(r2, rewards["mg2"])
        np.testing.assert_array_equal(core.single_reward(), rewards["single"])
        for name in ("soc", "k", "n_clipped", "prev_u", "failed", "engine_starts", "r_global", "r_soc", "r_engine",
                     "r_local_mg1", "r_local_mg2", "p_loss_kw", "loss_eng_kw", "fuel_rate_sum_g_per_s"):
            np.testing.assert_array_equal(getattr(core, name), getattr(ref.core, name), err_msg=f"{name}, step {step}")
        for name in ("engine_on", "run_s", "blocked"):
            np.testing.assert_array_equal(getattr(core.rules, name), getattr(ref.rules, name), err_msg=name)
        np.testing.assert_array_equal(core.out.buffer, ref.core.out.buffer)
        done = np.flatnonzero(core.done)
        if done.size:
            core.reset(done, [rngs[i] for i in done.tolist()])
            ref.reset(done, [ref_rngs[i] for i in done.tolist()])


def test_drive_rejects_nan_and_outside_episode_and_changes_nothing() -> None:
    core = BatchedCore(2, cycle=SEGMENT)
    core.reset(np.arange(2), [np.random.default_rng(i) for i in range(2)])
    u = np.array([[0.5, 2.0], [np.nan, 0.0]])
    with pytest.raises(ValueError, match=r"action for b-name \(vehicle 1\) is nan"):
        core.drive(u, ("a-name", "b-name")[::-1], 2)
    assert core.k.tolist() == [0, 0] and core.n_clipped.tolist() == [0, 0] and u[0, 1] == 2.0
    core.k[1] = core.episode_steps[1]
    with pytest.raises(ValueError, match="outside its episode"):
        core.drive(np.zeros((2, 2)))
    assert core.k[0] == 0


def test_a_copied_or_unpickled_core_keeps_its_state_views_on_its_packed_state() -> None:
    """copy.deepcopy and pickle copy views apart from their base (SuperSuit deep-copies the env): the
    core binds its state attributes to its own packed arrays again, so the copy steps as the original."""
    import copy
    import pickle

    core = BatchedCore(2, cycle=SEGMENT, initial_soc=(0.25, 0.35))
    core.reset(np.arange(2), [np.random.default_rng(i) for i in range(2)])
    core.advance(np.array([0.4, -0.2]), np.array([0.5, 1.0]))
    for twin in (copy.deepcopy(core), pickle.loads(pickle.dumps(core))):
        assert np.shares_memory(twin.soc, twin._fs) and np.shares_memory(twin.rules.engine_on, twin._flags)
        twin.reset([1], [np.random.default_rng(9)])
        ref = copy.deepcopy(core)
        ref.reset([1], [np.random.default_rng(9)])
        for _ in range(5):
            for c in (twin, ref):
                c.advance(np.array([0.4, 0.9]), np.array([0.5, -0.3]))
            np.testing.assert_array_equal(twin.observe(), ref.observe())
            assert twin.info(1) == ref.info(1) and twin.k.tolist() == ref.k.tolist()


def test_the_views_fast_call_equals_the_dispatched_step_and_last_step_reads_every_vehicle() -> None:
    """The N = 1 views drive the core's own commands through the compiled overload bound at construction
    (``core_step.bound_overload``); any other array goes through numba's dispatcher. Both give the same
    bits, and ``last_step``/``running`` read each vehicle as numpy does."""
    import copy
    import pickle

    from phev_marl.envs.core_step import advance_batch

    fast, slow = (BatchedCore(3, cycle=SEGMENT, initial_soc=(0.25, 0.35)) for _ in range(2))
    assert fast._advance_own is not advance_batch  # bound on numba 0.59-0.69 (pyproject's range)
    for core in (fast, slow):
        core.reset(np.arange(3), [np.random.default_rng(i) for i in range(3)])
    act = np.random.default_rng(3)
    for step in range(2 * int(fast.episode_steps[0])):
        u = act.uniform(-1.2, 1.2, (3, 2))
        fast._u[:] = u
        fast.drive(fast._u, ("a", "b"), 2)
        slow.drive(u.copy(), ("a", "b"), 2)
        np.testing.assert_array_equal(fast._fs, slow._fs, err_msg=f"step {step}")
        np.testing.assert_array_equal(fast._ints, slow._ints)
        for i in range(3):
            obs, info, rewards, failed, truncated = fast.last_step(i)
            np.testing.assert_array_equal(obs, fast.observe()[i])
            assert info == fast.info(i) == {k: float(v[i]) for k, v in fast.info_arrays().items()}
            assert rewards == [float(fast.agent_rewards()[0][i]), float(fast.agent_rewards()[1][i]),
                               float(fast.single_reward()[i]), float(fast.r_local_mg2[i])]
            assert (failed, truncated) == (bool(fast.failed[i]), bool(fast.truncated[i]))
            assert fast.running(i) == bool(fast.started[i] and not fast.done[i])
        done = np.flatnonzero(fast.done)
        for core in (fast, slow):
            if done.size:
                core.reset(done, [np.random.default_rng(100 + step + i) for i in done.tolist()])
    twin = pickle.loads(pickle.dumps(copy.deepcopy(fast)))
    assert twin._advance_own is not None and twin.running(0) == fast.running(0)
