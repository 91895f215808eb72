"""API, determinism, physics-bookkeeping and argument tests of the PettingZoo and Gymnasium envs."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import phev_marl.envs  # noqa: F401  (registers the Gymnasium ids)
from phev_marl import cycles
from phev_marl.envs import INFO_KEYS, MultiModePHEVJointEnv, MultiModePHEVSingleEnv, multimode_phev_v0, rewards
from phev_marl.envs.multimode_phev import ACCEL_REF_MPS2, SOC_OBS_SCALE, MultiModePHEVEnv, sim_commands
from phev_marl.sim import load_vehicle, simulate

SHORT = cycles.load("udds").segment(0, 60)  # 60 steps: idle, then the first launch
MEDIUM = cycles.load("udds").segment(0, 200)
AGENT_NAME_WARNING = "We recommend agents to be named"  # PettingZoo's style hint; the names are the spec
# At a standstill with SoC on its target the observation is legitimately [0, 0] (PettingZoo's hint).
ZERO_OBS_WARNING = "Observation numpy array is all zeros"


def _unexpected(caught) -> list[str]:
    return [str(w.message) for w in caught
            if AGENT_NAME_WARNING not in str(w.message) and ZERO_OBS_WARNING not in str(w.message)]


def _act(u1: float, u2: float) -> dict[str, np.ndarray]:
    return {"mg1": np.array([u1], np.float32), "mg2": np.array([u2], np.float32)}


def _random_actions(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    return rng.uniform(-scale, scale, size=(n, 2)).astype(np.float32)


class ReplayController:
    """Plays back a recorded (T, 2) sequence of applied commands through phev_marl.sim.simulate."""

    def __init__(self, commands: np.ndarray) -> None:
        self.commands = np.asarray(commands, dtype=np.float64)
        self.k = 0

    def __call__(self, obs):
        u1, u2 = self.commands[obs.step]
        return np.array([u1]), np.array([u2])


# -- upstream checkers -------------------------------------------------------------------------


def test_parallel_api_test_passes_through_the_end_of_a_cycle() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(multimode_phev_v0.parallel_env(cycle=SHORT), num_cycles=100)
    assert _unexpected(caught) == []


def test_aec_api_test_passes() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(multimode_phev_v0.env(cycle=SHORT), num_cycles=100)
    assert _unexpected(caught) == []


def test_v0_module_entry_points() -> None:
    par = multimode_phev_v0.parallel_env(cycle=SHORT)
    assert isinstance(par, MultiModePHEVEnv)
    assert par.metadata["name"] == "multimode_phev_v0"
    assert par.possible_agents == ["mg1", "mg2"]
    aec = multimode_phev_v0.env(cycle=SHORT)
    raw = multimode_phev_v0.raw_env(cycle=SHORT)
    assert aec.unwrapped.metadata["name"] == raw.metadata["name"] == "multimode_phev_v0"
    aec.reset(seed=1)
    assert aec.agent_selection == "mg1"


@pytest.mark.parametrize("env_id", ["phev_marl/MultiModePHEV-Single-v0", "phev_marl/MultiModePHEV-Joint-v0"])
def test_gymnasium_check_env_without_warnings(env_id: str) -> None:
    env = gym.make(env_id, cycle=SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_gym_make_passive_checker_quiet_over_a_whole_episode() -> None:
    env = gym.make("phev_marl/MultiModePHEV-Joint-v0", cycle=SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0)
        truncated = False
        steps = 0
        while not truncated:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            assert not terminated
            steps += 1
    assert steps == SHORT.n_steps
    assert [str(w.message) for w in caught] == []


def test_import_registers_gym_ids_without_torch() -> None:
    code = ("import sys, phev_marl.envs, gymnasium; "
            "assert 'phev_marl/MultiModePHEV-Single-v0' in gymnasium.registry; "
            "assert 'phev_marl/MultiModePHEV-Joint-v0' in gymnasium.registry; "
            "import phev_marl.envs; assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


# -- spaces, info, observation -----------------------------------------------------------------


def test_spaces_are_the_same_objects_and_normalised() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT, observation=["t_dem", "soc", "speed", "prev_actions"])
    assert env.observation_space("mg1") is env.observation_space("mg1") is env.observation_spaces["mg2"]
    assert env.action_space("mg2") is env.action_spaces["mg2"]
    for agent in env.possible_agents:
        act, obs = env.action_space(agent), env.observation_space(agent)
        assert act == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        assert obs.shape == (5,) and obs.dtype == np.float32
        assert np.all(obs.low == -1.0) and np.all(obs.high == 1.0)
    with pytest.raises(ValueError, match="unknown agent 'engine'"):
        env.observation_space("engine")


def test_info_keys_identical_at_reset_and_every_step_and_all_floats() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT)
    _, infos = env.reset(seed=3)
    rng = np.random.default_rng(3)
    all_infos = [infos]
    while env.agents:
        u = _random_actions(rng, 1)[0]
        _, _, _, _, infos = env.step(_act(*u))
        all_infos.append(infos)
    for infos in all_infos:
        assert set(infos) == {"mg1", "mg2"}
        for info in infos.values():
            assert tuple(info) == INFO_KEYS
            assert all(type(v) is float for v in info.values())


def test_observation_scaling_and_timing() -> None:
    veh = load_vehicle()
    env = multimode_phev_v0.parallel_env(
        cycle=MEDIUM, initial_soc=0.4, observation=["t_dem", "soc", "speed", "accel", "prev_actions", "progress"])
    obs, _ = env.reset(seed=0)
    d = veh.driveline
    t_ref = d.mg2_to_wheel_ratio * veh.mg2.max_torque.y.max() + d.engine_to_wheel_ratio * veh.engine.max_torque.y.max()
    assert env.core.t_ref_nm == pytest.approx(t_ref)
    t_dem = env.core.t_dem_nm[0]
    bat = veh.battery
    soc_before = 0.4
    rng = np.random.default_rng(0)
    prev = np.zeros(2)
    for k in range(MEDIUM.n_steps):
        o = obs["mg1"]
        np.testing.assert_array_equal(o, obs["mg2"])
        assert o.dtype == np.float32 and o.shape == (7,)
        expected = [
            np.clip(t_dem[k] / t_ref, -1, 1),
            np.clip((soc_before - 0.4) / SOC_OBS_SCALE, -1, 1),  # relative to soc_ref = initial SoC
            MEDIUM.step_speed_mps[k] / veh.max_vehicle_speed_mps,
            np.clip(MEDIUM.accel_mps2[k] / ACCEL_REF_MPS2, -1, 1),
            prev[0], prev[1],
            2 * k / MEDIUM.n_steps - 1,
        ]
        np.testing.assert_allclose(o, np.array(expected, np.float32), atol=1e-6)
        u = _random_actions(rng, 1)[0]
        obs, _, _, _, infos = env.step(_act(*u))
        prev = u.astype(np.float64)
        soc_before = infos["mg1"]["soc"]
    final = obs["mg1"]
    assert final[0] == 0.0 and final[3] == 0.0 and final[6] == 1.0


def test_obs_arrays_are_fresh_each_step() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT)
    obs0, _ = env.reset(seed=0)
    snapshot = obs0["mg1"].copy()
    obs0["mg2"][:] = 5.0
    obs1, *_ = env.step(_act(0.0, 1.0))
    np.testing.assert_array_equal(obs0["mg1"], snapshot)
    assert obs1["mg1"] is not obs0["mg1"] and obs1["mg1"] is not obs1["mg2"]


# -- determinism -------------------------------------------------------------------------------


def _episode(env: MultiModePHEVEnv, seed: int, action_seed: int) -> tuple[str, list]:
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    record = [(obs, None, infos)]
    while env.agents:
        u = _random_actions(rng, 1, scale=1.2)[0]
        obs, rew, term, trunc, infos = env.step(_act(*u))
        record.append((obs, rew, infos, term, trunc))
    return env.cycle.name, record


def test_whole_learning_cycle_is_deterministic_for_a_seed() -> None:
    name_a, rec_a = _episode(multimode_phev_v0.parallel_env(initial_soc=(0.25, 0.35)), seed=7, action_seed=1)
    name_b, rec_b = _episode(multimode_phev_v0.parallel_env(initial_soc=(0.25, 0.35)), seed=7, action_seed=1)
    assert name_a == name_b and name_a.startswith("learning[")
    assert len(rec_a) == len(rec_b) == cycles.learning_cycle_fixed().n_steps + 1
    for step_a, step_b in zip(rec_a, rec_b):
        for part_a, part_b in zip(step_a, step_b):
            if part_a is None:
                assert part_b is None
                continue
            for agent in ("mg1", "mg2"):
                a, b = part_a[agent], part_b[agent]
                if isinstance(a, np.ndarray):
                    np.testing.assert_array_equal(a, b)
                else:
                    assert a == b
    assert rec_a[-1][4] == {"mg1": True, "mg2": True}


def test_seed_drives_cycle_order_and_initial_soc() -> None:
    env = multimode_phev_v0.parallel_env(initial_soc=(0.2, 0.4))
    seen = set()
    socs = []
    for seed in range(8):
        _, infos = env.reset(seed=seed)
        seen.add(env.cycle.name)
        socs.append(infos["mg1"]["soc"])
        assert 0.2 <= socs[-1] <= 0.4
        assert env.core.soc_ref[0] == socs[-1]  # soc_ref=None: the episode's initial SoC
    assert len(seen) > 1 and len(set(socs)) == 8
    env.reset(seed=3)
    first = (env.cycle.name, float(env.core.initial_soc[0]))
    env.reset()  # unseeded reset continues the generator: a new draw
    env.reset(seed=3)
    assert (env.cycle.name, float(env.core.initial_soc[0])) == first


# -- bookkeeping equals the simulator ----------------------------------------------------------


def test_episode_totals_equal_simulate_with_the_same_actions() -> None:
    env = multimode_phev_v0.parallel_env(cycle=MEDIUM, initial_soc=0.3, preset="paper")  # the plain MG1 mapping
    env.reset(seed=0)
    rng = np.random.default_rng(11)
    raw = _random_actions(rng, MEDIUM.n_steps, scale=1.3)
    raw[:, 1] = np.abs(raw[:, 1])  # mostly traction on MG2 so the engine runs in all three modes
    infos = None
    for u in raw:
        _, _, _, _, infos = env.step(_act(*u))
    assert not env.agents
    applied = np.array([sim_commands(a1, a2) for a1, a2 in np.clip(raw.astype(np.float64), -1.0, 1.0)])
    res = simulate(ReplayController(applied), MEDIUM, initial_soc=0.3)
    info = infos["mg1"]
    assert math.isclose(info["fuel_g"], res.summary["fuel_g"], rel_tol=1e-12, abs_tol=1e-9)
    assert info["soc"] == res.summary["soc_end"]
    assert math.isclose(info["fuel_corrected_g"], res.summary["fuel_corrected_g"], rel_tol=1e-12, abs_tol=1e-9)
    assert info["action_clipped"] == float(np.count_nonzero(np.abs(raw) > 1.0))
    assert res.summary["fuel_g"] > 0.0


def test_single_agent_env_equals_simulate_with_constant_mg2() -> None:
    env = MultiModePHEVSingleEnv(cycle=SHORT, initial_soc=0.3, preset="paper")  # the plain MG1 mapping
    env.reset(seed=0)
    u1 = np.linspace(-0.5, 0.8, SHORT.n_steps)
    for u in u1:
        _, _, _, truncated, info = env.step(np.array([u], np.float32))
    assert truncated
    commands = np.array([sim_commands(a, 1.0) for a in u1.astype(np.float32).astype(np.float64)])
    res = simulate(ReplayController(commands), SHORT, initial_soc=0.3)
    assert math.isclose(info["fuel_g"], res.summary["fuel_g"], rel_tol=1e-12, abs_tol=1e-9)
    assert info["soc"] == res.summary["soc_end"]


# -- rewards -----------------------------------------------------------------------------------


def test_parallel_rewards_follow_eq_24_to_26() -> None:
    _check_parallel_rewards(shaping=0.0)  # the paper's literal rewards


def test_parallel_rewards_with_potential_based_soc_shaping() -> None:
    _check_parallel_rewards(shaping=0.99)


def _check_parallel_rewards(shaping: float) -> None:
    env = multimode_phev_v0.parallel_env(cycle=MEDIUM, initial_soc=0.3, alpha=0.05, beta_low=7.0, preset="paper",
                                         relevance_ratio=0.4, soc_ref=0.308, soc_shaping=shaping)
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    below = 0
    infos_log: list = []
    soc_before = 0.3
    while env.agents:
        u = _random_actions(rng, 1)[0]
        # Random MG1 for 40 s, then MG1 idle (EV, MG2 driving) so that the SoC falls below soc_ref too.
        u1 = -1.0 if len(infos_log) >= 40 else float(u[0])
        _, rew, _, _, infos = env.step(_act(u1, abs(float(u[1]))))
        infos_log.append(infos)
        i1, i2 = infos["mg1"], infos["mg2"]
        r1, r2, rg = rewards.agent_rewards(i1["p_loss_kw"], i1["loss_eng_kw"], i1["soc"], 0.308, 0.05, 7.0, 0.4)
        shaped = rewards.soc_shaping_term(soc_before, i1["soc"], 0.308, 7.0, shaping) if shaping else 0.0
        soc_before = i1["soc"]
        r1 += shaped
        assert rew["mg1"] == pytest.approx(r1, rel=1e-12, abs=1e-12)
        assert rew["mg2"] == pytest.approx(r2, rel=1e-12, abs=1e-12)
        assert i1["r_global"] == i2["r_global"] == pytest.approx(rg, rel=1e-12, abs=1e-12)
        assert i1["r_local"] == pytest.approx(rewards.soc_term(i1["soc"], 0.308, 7.0) + shaped, rel=1e-12, abs=1e-12)
        assert i2["r_local"] == pytest.approx(-0.05 * i1["loss_eng_kw"], abs=1e-12)
        assert i1["p_loss_kw"] >= i1["loss_eng_kw"] - 1e-9
        below += i1["soc"] < 0.308
    assert 0 < below < len(infos_log)  # both branches of eq. 23 were exercised


def test_reward_can_include_motor_and_brake_losses() -> None:
    base = multimode_phev_v0.parallel_env(cycle=SHORT, preset="paper")  # the paper's P_loss
    full = multimode_phev_v0.parallel_env(cycle=SHORT, preset="paper", reward_includes_motor_losses=True)
    base.reset(seed=0)
    full.reset(seed=0)
    diffs = []
    for k in range(SHORT.n_steps):
        _, rb, *_, ib = base.step(_act(0.0, 1.0))
        _, rf, *_, i_f = full.step(_act(0.0, 1.0))
        assert i_f["mg1"]["p_loss_kw"] >= ib["mg1"]["p_loss_kw"]
        diffs.append(i_f["mg1"]["p_loss_kw"] - ib["mg1"]["p_loss_kw"])
        assert ib["mg1"]["fuel_g"] == i_f["mg1"]["fuel_g"]  # same physics, another reward
    assert max(diffs) > 0.1


def test_mg2_soc_term_adds_the_soc_term_to_mg2_only() -> None:
    kw = dict(cycle=MEDIUM, initial_soc=0.3, soc_ref=0.305, beta_low=40.0, beta_high=20.0)
    paper = multimode_phev_v0.parallel_env(**kw)
    both = multimode_phev_v0.parallel_env(mg2_soc_term=True, **kw)
    paper.reset(seed=1)
    both.reset(seed=1)
    rng = np.random.default_rng(2)
    nonzero = 0
    while paper.agents:
        u = _random_actions(rng, 1)[0]
        _, rp, *_, ip = paper.step(_act(float(u[0]), float(u[1])))
        _, rb, *_, ib = both.step(_act(float(u[0]), float(u[1])))
        soc_term = ip["mg1"]["r_local"]  # mg1's local term: the SoC term
        assert rb["mg1"] == rp["mg1"]
        assert rb["mg2"] == pytest.approx(rp["mg2"] + soc_term, rel=1e-12, abs=1e-12)
        assert ib["mg2"]["r_local"] == pytest.approx(ip["mg2"]["r_local"] + soc_term, rel=1e-12, abs=1e-12)
        nonzero += soc_term != 0.0
    assert nonzero > 10


def test_braking_soc_adds_what_a_stop_returns_to_the_soc_term_only() -> None:
    """With braking_soc the SoC term (eq. 23, surplus and shaping) sees ``soc + braking_soc(v)`` at the
    sample speed before and after each step; the physics and the other terms are those of the plain env."""
    kw = dict(cycle=MEDIUM, initial_soc=0.3, beta_low=40.0, beta_high=20.0, soc_shaping=0.9)
    plain = multimode_phev_v0.parallel_env(**kw)
    seen = multimode_phev_v0.parallel_env(braking_soc=True, **kw)
    plain.reset(seed=1)
    seen.reset(seed=1)
    veh = seen.core.vehicle
    v = MEDIUM.speed_mps
    rng = np.random.default_rng(2)
    soc_before, k, differ = 0.3, 0, 0
    while plain.agents:
        u = _random_actions(rng, 1)[0]
        _, rp, *_, ip = plain.step(_act(float(u[0]), float(u[1])))
        _, rs, *_, i_s = seen.step(_act(float(u[0]), float(u[1])))
        assert i_s["mg1"]["soc"] == ip["mg1"]["soc"] and i_s["mg1"]["fuel_g"] == ip["mg1"]["fuel_g"]
        assert rs["mg2"] == rp["mg2"]  # mg2's local term is the engine loss: unchanged
        soc = ip["mg1"]["soc"]
        expect = rewards.soc_local_term(soc_before + veh.braking_soc(v[k]), soc + veh.braking_soc(v[k + 1]), 0.3,
                                        40.0, 0.9, beta_high=20.0)
        assert i_s["mg1"]["r_local"] == pytest.approx(float(expect), rel=1e-12, abs=1e-12)
        differ += i_s["mg1"]["r_local"] != ip["mg1"]["r_local"]
        soc_before, k = soc, k + 1
    assert differ > 10


def test_equivalence_factor_prices_cell_energy_like_ecms() -> None:
    """With every loss in P_loss, -r_global / alpha is ECMS's equivalent fuel power
    P_fuel + s * P_batt (plus the starts' fuel) less the wheel and auxiliary power, every step; s = 1
    gives the paper's -alpha * P_loss exactly."""
    from phev_marl.envs.core import BatchedCore
    from phev_marl.sim.kernel import FIELD_INDEX as F

    n, alpha, s = 6, 0.1, 2.5
    paper = BatchedCore(n, preset="paper", cycle=MEDIUM, initial_soc=0.3, alpha=alpha, reward_includes_motor_losses=True)
    ecms = BatchedCore(n, preset="paper", cycle=MEDIUM, initial_soc=0.3, alpha=alpha, reward_includes_motor_losses=True,
                       equivalence_factor=s)
    for core in (paper, ecms):
        core.reset(np.arange(n), [np.random.default_rng(i) for i in range(n)])
    rng = np.random.default_rng(3)
    start_w = ecms._start_loss_w
    charging = discharging = 0
    for _ in range(MEDIUM.n_steps):
        u = rng.uniform(-1.0, 1.0, size=(2, n))
        was_on = ecms.engine_on.copy()
        for core in (paper, ecms):
            core.advance(u[0], u[1])
        o = ecms.out.buffer
        np.testing.assert_array_equal(paper.out.buffer, o)  # same physics, another reward
        np.testing.assert_allclose(paper.r_global, -alpha * paper.p_loss_kw, rtol=1e-12, atol=1e-12)
        started = ecms.engine_on & ~was_on
        eq_w = (o[F["p_fuel_w"]] + s * o[F["p_batt_internal_w"]] + started * start_w
                - o[F["p_wheel_w"]] - o[F["p_aux_w"]])
        np.testing.assert_allclose(-ecms.r_global / alpha * 1e3, eq_w, rtol=1e-9, atol=1e-6)
        charging += int((o[F["p_batt_internal_w"]] < -1e3).sum())
        discharging += int((o[F["p_batt_internal_w"]] > 1e3).sum())
    assert charging > 0 and discharging > 0  # both signs of the cell power were priced
    with pytest.raises(ValueError, match="equivalence_factor"):
        multimode_phev_v0.parallel_env(equivalence_factor=-1.0)


@pytest.mark.parametrize("cls", [MultiModePHEVSingleEnv, MultiModePHEVJointEnv])
def test_gym_rewards_follow_eq_22(cls) -> None:
    env = cls(cycle=SHORT, preset="paper", initial_soc=0.3, soc_ref=0.32, alpha=0.2, beta_low=3.0)
    env.reset(seed=0)
    action = np.full(env.action_space.shape, -1.0, np.float32)  # MG1 idle: SoC stays below soc_ref
    truncated = False
    while not truncated:
        _, reward, _, truncated, info = env.step(action)
        expected = rewards.single_agent_reward(info["p_loss_kw"], info["soc"], 0.32, 0.2, 3.0)
        assert reward == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert info["r_local"] == pytest.approx(-3.0 * abs(0.32 - info["soc"]), abs=1e-12)


def test_reward_functions_accept_arrays() -> None:
    soc = np.array([0.25, 0.30, 0.35])
    np.testing.assert_allclose(rewards.soc_term(soc, 0.3, 10.0), [-0.5, 0.0, 0.0], atol=1e-12)
    r1, r2, rg = rewards.agent_rewards(np.array([10.0]), np.array([8.0]), np.array([0.35]), 0.3, 0.1, 10.0, 0.2)
    np.testing.assert_allclose([r1[0], r2[0], rg[0]], [-0.2, -1.0, -1.0])


# -- gym envs ----------------------------------------------------------------------------------


def test_joint_env_matches_parallel_env_physics() -> None:
    joint = MultiModePHEVJointEnv(cycle=SHORT)
    par = multimode_phev_v0.parallel_env(cycle=SHORT)
    joint.reset(seed=0)
    par.reset(seed=0)
    rng = np.random.default_rng(2)
    for u in _random_actions(rng, SHORT.n_steps):
        obs_j, _, _, trunc_j, info_j = joint.step(u)
        obs_p, _, _, trunc_p, info_p = par.step(_act(*u))
        np.testing.assert_array_equal(obs_j, obs_p["mg1"])
        assert info_j["fuel_g"] == info_p["mg1"]["fuel_g"] and info_j["soc"] == info_p["mg1"]["soc"]
        assert trunc_j == trunc_p["mg1"]
    assert trunc_j


def test_single_env_mg2_rule_is_configurable() -> None:
    env = MultiModePHEVSingleEnv(cycle=SHORT, u_mg2_constant=0.5)
    env.reset(seed=0)
    mg2 = []
    for _ in range(SHORT.n_steps):
        *_, info = env.step(np.zeros(1, np.float32))
        mg2.append(info["mg2_torque_nm"])
    assert max(mg2) > 0.0
    assert env.u_mg2_constant == 0.5


def test_render_ansi_returns_one_line() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT, render_mode="ansi")
    env.reset(seed=0)
    env.step(_act(0.0, 1.0))
    line = env.render()
    assert isinstance(line, str) and "\n" not in line and "SoC=" in line
    genv = MultiModePHEVSingleEnv(cycle=SHORT, render_mode="ansi")
    genv.reset(seed=0)
    assert "\n" not in genv.render()


def test_soc_window_override_builds_a_new_vehicle() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT, soc_window=(0.2, 0.8), initial_soc=0.5)
    assert (env.core.vehicle.battery.soc_min, env.core.vehicle.battery.soc_max) == (0.2, 0.8)
    obs, _ = env.reset(seed=0)
    assert obs["mg1"][1] == pytest.approx(0.0)
    veh = dataclasses.replace(load_vehicle(), name="copy")
    assert multimode_phev_v0.parallel_env(cycle=SHORT, vehicle=veh).core.vehicle is veh
    assert multimode_phev_v0.parallel_env(cycle=SHORT, vehicle="immd_phev").core.vehicle.name == load_vehicle().name


# -- bad actions -------------------------------------------------------------------------------


@pytest.fixture()
def running_env() -> MultiModePHEVEnv:
    env = multimode_phev_v0.parallel_env(cycle=SHORT)
    env.reset(seed=0)
    return env


def test_nan_and_inf_actions_name_the_agent(running_env) -> None:
    with pytest.raises(ValueError, match=r"agent 'mg1'.*NaN or inf"):
        running_env.step(_act(float("nan"), 0.0))
    with pytest.raises(ValueError, match=r"agent 'mg2'.*NaN or inf"):
        running_env.step(_act(0.0, float("inf")))


def test_wrong_action_shape_is_rejected(running_env) -> None:
    bad = {"mg1": np.zeros(2, np.float32), "mg2": np.zeros(1, np.float32)}
    with pytest.raises(ValueError, match=r"agent 'mg1'.*expected shape \(1,\), got \(2,\)"):
        running_env.step(bad)
    with pytest.raises(ValueError, match=r"expected shape \(1,\), got \(\)"):
        running_env.step({"mg1": np.zeros(1), "mg2": 0.5})
    with pytest.raises(ValueError, match=r"agent 'mg2' must be a numeric array"):
        running_env.step({"mg1": np.zeros(1), "mg2": "fast"})


def test_missing_and_unknown_agent_keys_are_rejected(running_env) -> None:
    with pytest.raises(ValueError, match=r"missing \['mg2'\]"):
        running_env.step({"mg1": np.zeros(1, np.float32)})
    with pytest.raises(ValueError, match=r"unknown \['engine'\]"):
        running_env.step({**_act(0.0, 0.0), "engine": np.zeros(1, np.float32)})
    with pytest.raises(ValueError, match="actions must be a dict"):
        running_env.step([np.zeros(1), np.zeros(1)])


def test_out_of_range_actions_are_clipped_and_counted(running_env) -> None:
    ref = multimode_phev_v0.parallel_env(cycle=SHORT)
    ref.reset(seed=0)
    for k in range(40):
        _, _, _, _, infos = running_env.step(_act(3.0, -1.5))
        _, _, _, _, ref_infos = ref.step(_act(1.0, -1.0))
        assert infos["mg1"]["action_clipped"] == infos["mg2"]["action_clipped"] == 2.0 * (k + 1)
        assert infos["mg1"]["soc"] == ref_infos["mg1"]["soc"]
    running_env.reset(seed=0)
    _, infos = running_env.reset(seed=0)
    assert infos["mg1"]["action_clipped"] == 0.0


def test_step_outside_an_episode_is_rejected() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT)
    with pytest.raises(ValueError, match="call reset"):
        env.step(_act(0.0, 0.0))
    env.reset(seed=0)
    while env.agents:
        env.step(_act(0.0, 1.0))
    with pytest.raises(ValueError, match="episode has ended"):
        env.step(_act(0.0, 0.0))
    genv = MultiModePHEVSingleEnv(cycle=SHORT)
    with pytest.raises(ValueError, match="before reset"):
        genv.step(np.zeros(1, np.float32))


def test_gym_bad_actions() -> None:
    single = MultiModePHEVSingleEnv(cycle=SHORT)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"u_mg1.*NaN or inf"):
        single.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(1,\), got \(2,\)"):
        single.step(np.zeros(2, np.float32))
    joint = MultiModePHEVJointEnv(cycle=SHORT)
    joint.reset(seed=0)
    with pytest.raises(ValueError, match=r"u_mg2.*NaN or inf"):
        joint.step(np.array([0.0, np.inf], np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(2,\), got \(1,\)"):
        joint.step(np.zeros(1, np.float32))
    *_, info = joint.step(np.array([-2.0, 2.0], np.float32))
    assert info["action_clipped"] == 2.0


# -- bad arguments -----------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"cycle": "not_a_cycle"}, "Unknown drive cycle 'not_a_cycle'"),
    ({"cycle": 42}, "cycle must be a cycle name, a DriveCycle or a list of them"),
    ({"cycle": "missing/file.csv"}, "not found"),
    ({"initial_soc": 0.95}, r"initial_soc=0.95 lies outside the SoC window \[0.15, 0.85\]"),
    ({"initial_soc": (0.3, 0.2)}, "must have low <= high"),
    ({"initial_soc": (0.1, 0.3)}, "lies outside the SoC window"),
    ({"initial_soc": (0.2, 0.3, 0.4)}, r"\(low, high\) pair"),
    ({"initial_soc": "0.3"}, "initial_soc must be a number"),
    ({"initial_soc": float("nan")}, "initial_soc must be finite"),
    ({"soc_window": (0.5, 0.4)}, r"soc_window=\(0.5, 0.4\) is not a valid SoC window"),
    ({"soc_window": 0.5}, r"soc_window must be None or a \(soc_min, soc_max\) pair"),
    ({"soc_window": (0.3, 0.9), "initial_soc": 0.28}, r"lies outside the SoC window \[0.3, 0.9\]"),
    ({"alpha": 0.0}, "alpha must be > 0.0"),
    ({"alpha": "big"}, "alpha must be a number"),
    ({"beta_low": -1.0}, "beta_low must be >= 0.0"),
    ({"relevance_ratio": float("nan")}, "relevance_ratio must be finite"),
    ({"relevance_ratio": -0.1}, "relevance_ratio must be >= 0.0"),
    ({"soc_ref": 0.9}, "soc_ref=0.9 lies outside the SoC window"),
    ({"observation": ["t_dem", "rpm"]}, "unknown observation feature 'rpm'"),
    ({"observation": ["soc", "soc"]}, "lists a feature twice"),
    ({"observation": "speed"}, "must be a list of feature names"),
    ({"observation": []}, "at least one feature"),
    ({"vehicle": 3.0}, "vehicle must be None"),
    ({"vehicle": "no_such_car"}, "unknown vehicle 'no_such_car'"),
    ({"reward_includes_motor_losses": "yes"}, "must be True or False"),
    ({"render_mode": "video"}, r"render_mode must be None or one of \['ansi', 'rgb_array', 'human'\]"),
])
def test_bad_arguments_are_rejected(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        multimode_phev_v0.parallel_env(**kwargs)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"u_mg2_constant": 1.5}, "u_mg2_constant must be <= 1.0"),
    ({"u_mg2_constant": float("inf")}, "u_mg2_constant must be finite"),
    ({"initial_soc": 0.05}, "lies outside the SoC window"),
    ({"render_mode": "rgb"}, r"render_mode must be None or one of \['ansi', 'rgb_array', 'human'\]"),
])
def test_bad_gym_arguments_are_rejected(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        MultiModePHEVSingleEnv(**kwargs)


def test_gym_make_forwards_arguments_and_rejects_bad_ones() -> None:
    env = gym.make("phev_marl/MultiModePHEV-Single-v0", cycle="udds", observation=["t_dem", "soc", "progress"])
    assert env.observation_space.shape == (3,)
    with pytest.raises(ValueError, match="unknown observation feature"):
        gym.make("phev_marl/MultiModePHEV-Joint-v0", observation=["torque"])


def test_cycle_argument_forms(tmp_path) -> None:
    fixed = multimode_phev_v0.parallel_env(cycle="learning_fixed")
    fixed.reset(seed=0)
    assert fixed.cycle.name == "learning[0,1,2,3]"
    fixed.reset(seed=1)
    assert fixed.cycle.name == "learning[0,1,2,3]"
    path = tmp_path / "ramp.csv"
    path.write_text("time_s,speed_kmh\n0,0\n1,3.6\n2,7.2\n3,7.2\n4,0\n", encoding="utf-8")
    env = multimode_phev_v0.parallel_env(cycle=str(path))
    env.reset(seed=0)
    assert env.cycle.name == "ramp" and env.core.n_steps == 4
    steps = 0
    while env.agents:
        env.step(_act(0.0, 1.0))
        steps += 1
    assert steps == 4
    wltc = multimode_phev_v0.parallel_env(cycle="WLTP")
    wltc.reset(seed=0)
    assert wltc.cycle.name == "wltc"


def test_engine_starts_are_priced_in_the_reward_and_counted_in_the_info() -> None:
    """A start burns start_fuel_g for no work: an engine loss of that energy in its step (P_loss and
    Loss_eng), and the info's start count and fuel_total_g equal the simulator's summary."""
    veh = load_vehicle()
    env = multimode_phev_v0.parallel_env(cycle=MEDIUM, initial_soc=0.3, preset="paper")  # the plain MG1 mapping
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    raw = np.clip(_random_actions(rng, MEDIUM.n_steps, scale=1.0), -1, 1)
    raw[::7, 0] = -1.0  # MG1 idle now and then: the engine stops and restarts
    start_energy_kw = veh.engine.start_fuel_g * veh.engine.fuel_lhv_j_per_g / veh.dt_s * 1e-3
    infos, prev_on, starts = None, False, 0
    for u in raw:
        _, _, _, _, infos = env.step(_act(*u))
        info = infos["mg1"]
        on = info["mode"] >= 1
        out = env.core.out.as_dict(0)
        expected = out["loss_eng_w"] * 1e-3 + (start_energy_kw if on and not prev_on else 0.0)
        assert info["loss_eng_kw"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        starts += on and not prev_on
        prev_on = on
    assert starts > 3
    applied = np.array([sim_commands(a1, a2) for a1, a2 in raw.astype(np.float64)])
    res = simulate(ReplayController(applied), MEDIUM, initial_soc=0.3)
    assert infos["mg1"]["engine_starts"] == res.summary["engine_starts"] == starts
    assert math.isclose(infos["mg1"]["fuel_total_g"], res.summary["fuel_total_g"], rel_tol=1e-12, abs_tol=1e-9)


def test_agent_features_tell_the_agents_apart_and_only_they_differ() -> None:
    env = multimode_phev_v0.parallel_env(cycle=SHORT, observation=["t_dem", "soc", "agent_id", "own_prev_action"])
    assert env.observation_space("mg2").shape == (4,)
    obs, _ = env.reset(seed=0)
    assert obs["mg1"].tolist()[2:] == [-1.0, 0.0] and obs["mg2"].tolist()[2:] == [1.0, 0.0]
    obs, *_ = env.step(_act(0.25, -0.5))
    assert obs["mg1"][2:].tolist() == [-1.0, 0.25] and obs["mg2"][2:].tolist() == [1.0, -0.5]
    np.testing.assert_array_equal(obs["mg1"][:2], obs["mg2"][:2])
    single = MultiModePHEVSingleEnv(cycle=SHORT, observation=["soc", "agent_id", "own_prev_action"])
    single.reset(seed=0)
    assert single.step(np.array([0.25], np.float32))[0][1:].tolist() == [-1.0, 0.25]  # the single env is mg1


@pytest.mark.parametrize("make", [
    lambda **kw: MultiModePHEVJointEnv(**kw),
    lambda **kw: gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, vectorization_mode="vector_entry_point",
                              **kw),
])
def test_joint_actor_rejects_agent_features(make) -> None:
    with pytest.raises(ValueError, match=r"\['agent_id'\] tell the two agents .* drop them"):
        make(cycle=SHORT, observation=["t_dem", "agent_id"])


def test_charge_guard_blocks_engine_charging_until_the_band_below_the_ceiling() -> None:
    """``charge_guard``: blocked from the ceiling until the seen SoC is ``band`` below it; while blocked MG1
    is idle and MG2 not below 0, other vehicles' commands are untouched."""
    from phev_marl.envs.rules import CHARGE_CEILING_BAND, charge_guard

    ceiling = np.full(3, 0.30)
    blocked = np.zeros(3, dtype=bool)
    path = [0.295, 0.300, 0.299, 0.2975, 0.300 - CHARGE_CEILING_BAND + 1e-4, 0.300 - CHARGE_CEILING_BAND, 0.298]
    states = []
    for seen in path:
        u1, u2 = np.full(3, 0.6), np.array([-0.5, 0.4, -0.1])
        charge_guard(u1, u2, np.array([seen, 0.2, 0.2]), ceiling, blocked)
        states.append(bool(blocked[0]))
        assert not blocked[1:].any() and u1[1:].tolist() == [0.6, 0.6] and u2[1:].tolist() == [0.4, -0.1]
        assert (u1[0], u2[0]) == ((0.0, 0.0) if blocked[0] else (0.6, -0.5))
    assert states == [False, True, True, True, True, False, False]
    with pytest.raises(ValueError, match="charge_ceiling must be"):
        multimode_phev_v0.parallel_env(charge_ceiling=0.5)


def test_mg1_min_on_s_keeps_a_started_engine_running() -> None:
    """``mg1_min_on_s``: once started, the engine runs at least that many steps whatever mg1 asks (it
    asks for EV most of the time here); without it the same actions stop the engine sooner. (The
    learned controllers apply the same rule: tests/test_train.py.)"""
    cyc = cycles.load("udds").segment(0, 400)
    rng = np.random.default_rng(4)
    u1 = np.where(rng.uniform(size=cyc.n_steps) < 0.1, 1.0, -1.0)  # a start now and then, EV otherwise
    runs: dict[int, list[int]] = {}
    for min_on in (0, 15):
        env = multimode_phev_v0.parallel_env(cycle=cyc, initial_soc=0.3, mg1_min_on_s=min_on)
        env.reset(seed=0)
        modes = []
        for a in u1:
            env.step(_act(float(a), 1.0))
            modes.append(env.core.out.as_dict(0)["mode"] >= 1)
        on = np.array(modes, dtype=int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on, [0]])))
        runs[min_on] = (edges[1::2] - edges[::2]).tolist()  # lengths of the engine's runs
        info = env.core.info(0)
        assert info["engine_starts"] == len(runs[min_on]) > 3
    assert min(runs[15][:-1]) >= 15  # every run but a last one cut by the cycle's end
    assert min(runs[0]) < 15  # the test can fail: without the hold the runs are shorter
    with pytest.raises(ValueError, match="mg1_min_on_s must be an integer"):
        multimode_phev_v0.parallel_env(mg1_min_on_s=2.5)


def test_mg1_hysteresis_and_minimum_load_follow_the_engine_state() -> None:
    """``mg1_start_threshold`` / ``mg1_min_load``: a stopped engine starts in series only from
    ``g >= start_threshold``, a running one keeps generating down to ``MG1_ON_THRESHOLD``, and a generating
    MG1 is commanded ``min_load + (1 - min_load) g``; the env's episode equals the simulator driven with
    those commands (so the simulator's energy audit covers it)."""
    from phev_marl.envs.rules import MG1_ON_THRESHOLD

    thr, lo = 0.15, 0.2
    env = multimode_phev_v0.parallel_env(cycle=MEDIUM, initial_soc=0.3, preset="paper", mg1_start_threshold=thr,
                                         mg1_min_load=lo)
    env.reset(seed=0)
    rng = np.random.default_rng(8)
    g = rng.uniform(0.0, 0.3, MEDIUM.n_steps)  # mostly inside the hysteresis band [0.02, 0.15)
    raw = np.stack([2.0 * g - 1.0, np.ones_like(g)], axis=1).astype(np.float32)  # MG2 covers what it can
    applied, on_before, infos = [], False, None
    blocked = held = 0
    for u in raw:
        gf = 0.5 * (float(u[0]) + 1.0)
        c1, c2 = sim_commands(float(u[0]), float(u[1]), engine_on=on_before, start_threshold=thr, min_load=lo)
        _, _, _, _, infos = env.step(_act(*u))
        out = env.core.out.as_dict(0)
        if MG1_ON_THRESHOLD <= gf < thr:
            if on_before:
                held += 1
                assert c1 == pytest.approx(lo + (1.0 - lo) * gf, rel=1e-12)
            else:
                blocked += 1
                assert c1 == 0.0
        if out["mode"] == 1 and out["clamp_flags"] == 0:  # series: MG1 generates at least min_load of its rating
            assert out["u_mg1_applied"] >= lo
        applied.append((c1, c2))
        on_before = out["mode"] >= 1
    assert blocked > 5 and held > 5
    res = simulate(ReplayController(np.array(applied)), MEDIUM, initial_soc=0.3)
    info = infos["mg1"]
    assert math.isclose(info["fuel_g"], res.summary["fuel_g"], rel_tol=1e-12, abs_tol=1e-9)
    assert info["soc"] == res.summary["soc_end"] and info["engine_starts"] == res.summary["engine_starts"]
    assert abs(res.summary["energy_residual_j"]) < 1e-6 * res.summary["fuel_g"] * load_vehicle().engine.fuel_lhv_j_per_g
    # The paper's plain load fraction: the same actions without the options start more often.
    plain = multimode_phev_v0.parallel_env(cycle=MEDIUM, initial_soc=0.3, preset="paper")
    plain.reset(seed=0)
    for u in raw:
        _, _, _, _, pinfo = plain.step(_act(*u))
    assert pinfo["mg1"]["engine_starts"] > info["engine_starts"]


def test_mg1_start_cost_moves_the_whole_start_fuel_into_mg1s_reward() -> None:
    veh = load_vehicle()
    start_kw = veh.engine.start_fuel_g * veh.engine.fuel_lhv_j_per_g / veh.dt_s * 1e-3
    kw = dict(cycle=MEDIUM, initial_soc=0.3, alpha=0.1, relevance_ratio=0.2)
    a, b = multimode_phev_v0.parallel_env(**kw), multimode_phev_v0.parallel_env(**kw, mg1_start_cost=True)
    a.reset(seed=0)
    b.reset(seed=0)
    rng = np.random.default_rng(3)
    raw = np.clip(_random_actions(rng, MEDIUM.n_steps), -1, 1)
    raw[::4, 0] = -1.0
    starts = 0
    for u in raw:
        _, ra, _, _, ia = a.step(_act(*u))
        _, rb, _, _, ib = b.step(_act(*u))
        started = ib["mg1"]["engine_starts"] - starts
        starts = ib["mg1"]["engine_starts"]
        assert rb["mg2"] == ra["mg2"]  # mg2's reward and the physics are unchanged
        assert ib["mg1"]["fuel_g"] == ia["mg1"]["fuel_g"]
        assert rb["mg1"] == pytest.approx(ra["mg1"] - 0.1 * start_kw * started, rel=1e-12, abs=1e-12)
        assert ib["mg1"]["r_local"] == pytest.approx(ia["mg1"]["r_local"] - 0.1 * start_kw * started, abs=1e-12)
    assert starts > 3


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"mg1_start_threshold": 0.01}, "mg1_start_threshold must be >= 0.02"),
    ({"mg1_start_threshold": 0.7}, "mg1_start_threshold must be <= 0.5"),
    ({"mg1_min_load": -0.1}, "mg1_min_load must be >= 0.0"),
    ({"mg1_min_load": float("nan")}, "mg1_min_load must be finite"),
    ({"mg1_start_cost": "yes"}, "mg1_start_cost must be True or False"),
    ({"beta_high": -1.0}, "beta_high must be >= 0.0"),
])
def test_bad_mg1_map_arguments_are_rejected(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        multimode_phev_v0.parallel_env(**kwargs)


def test_beta_high_charges_a_surplus_like_a_deficit() -> None:
    """``beta_high``: the SoC term adds ``-beta_high * max(0, soc - soc_ref)`` and its potential-based
    shaping; 0 (the default) is the paper's eq. 23, bit for bit."""
    soc_b = np.array([0.27, 0.29, 0.30, 0.281, 0.279])
    soc_a = np.array([0.271, 0.291, 0.299, 0.279, 0.281])
    ref, bl, bh, g = 0.28, 300.0, 100.0, 0.99
    got = rewards.soc_local_term(soc_b, soc_a, ref, bl, g, beta_high=bh)
    phi = lambda s: -(bl * np.maximum(0.0, ref - s) + bh * np.maximum(0.0, s - ref)) / (1.0 - g)  # noqa: E731
    want = -bl * np.maximum(0.0, ref - soc_a) - bh * np.maximum(0.0, soc_a - ref) + g * phi(soc_a) - phi(soc_b)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(rewards.soc_local_term(soc_b, soc_a, ref, bl, g),
                                  rewards.soc_local_term(soc_b, soc_a, ref, bl, g, beta_high=0.0))
    # In the env: the same physics, mg1's reward differs by exactly the surplus terms.
    kw = dict(cycle=MEDIUM, initial_soc=0.3, preset="paper", soc_shaping=g)
    a, b = multimode_phev_v0.parallel_env(**kw), multimode_phev_v0.parallel_env(**kw, beta_high=bh)
    a.reset(seed=0)
    b.reset(seed=0)
    rng = np.random.default_rng(1)
    soc_before, above = 0.3, 0
    for u in np.clip(_random_actions(rng, MEDIUM.n_steps), -1, 1):
        _, ra, _, _, ia = a.step(_act(*u))
        _, rb, _, _, ib = b.step(_act(*u))
        s = ib["mg1"]["soc"]
        assert s == ia["mg1"]["soc"] and rb["mg2"] == ra["mg2"]
        extra = -bh * max(0.0, s - 0.3) + bh / (1 - g) * (max(0.0, soc_before - 0.3) - g * max(0.0, s - 0.3))
        assert rb["mg1"] == pytest.approx(ra["mg1"] + extra, rel=1e-9, abs=1e-9)
        above += s > 0.3
        soc_before = s
    assert above > 10
