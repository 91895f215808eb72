"""The batched views of the env core: the native TorchRL env and the Gymnasium vector envs.

Equivalence: for the same seeds (hence phase orders and initial SoCs) and actions, the batched
TorchRL env equals N separate PettingZoo envs through TorchRL's ``PettingZooWrapper`` (and N Gym
envs through ``GymWrapper``), and the native Gymnasium vector env equals ``SyncVectorEnv`` over the
single envs, over whole episodes including auto-resets and a partial reset of some vehicles.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import parallel_seed_test
from torchrl.envs import GymWrapper
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType, check_env_specs, step_mdp

import phev_marl.envs  # noqa: F401  (registers the Gymnasium ids)
from phev_marl import cycles
from phev_marl.envs import BatchedCore, INFO_KEYS, make_torchrl_env, multimode_phev_v0, vehicle_seeds

SHORT = cycles.load("udds").segment(0, 40)  # 40 steps: idle, then the first launch
KW = dict(cycle=SHORT, initial_soc=(0.25, 0.35), observation=["t_dem", "soc", "speed", "prev_actions"])
GYM_IDS = {"single": "phev_marl/MultiModePHEV-Single-v0", "joint": "phev_marl/MultiModePHEV-Joint-v0"}


def _reference_envs(system: str, n: int, seed: int, **kw):
    envs = []
    for s in vehicle_seeds(seed, n):
        if system == "multi":
            env = PettingZooWrapper(multimode_phev_v0.parallel_env(**kw), group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
                                    use_mask=False, categorical_actions=False, done_on_any=False)
        else:
            env = GymWrapper(gym.make(GYM_IDS[system], **kw))
        envs.append((env, s))
    return envs


def _actions(rng: np.random.Generator, system: str, n: int) -> torch.Tensor:
    m = {"multi": (2, 1), "single": (1,), "joint": (2,)}[system]
    return torch.from_numpy(rng.uniform(-1.2, 1.2, size=(n, *m)).astype(np.float32))


def _compare(batched, refs, system: str, i: int) -> None:
    ref = refs[i]
    if system == "multi":
        for key in ("observation", "reward", "done", "terminated", "truncated"):
            if ("agents", key) in ref.keys(True):
                torch.testing.assert_close(batched["agents", key][i], ref["agents", key], rtol=0, atol=0)
        for key in INFO_KEYS:
            torch.testing.assert_close(batched["agents", "info", key][i], ref["agents", "info", key], rtol=1e-6,
                                       atol=1e-4)
    else:
        for key in ("observation", "reward"):
            if key in ref.keys():
                torch.testing.assert_close(batched[key][i], ref[key], rtol=0, atol=0)
    for key in ("done", "terminated", "truncated"):
        assert bool(batched[key][i]) == bool(ref[key].reshape(-1)[0]), key


@pytest.mark.parametrize("system", ["multi", "single", "joint", "multi_agent_features", "multi_cycle_mix",
                                    "joint_cycle_mix"])
def test_batched_torchrl_env_equals_separate_wrapped_envs(system: str) -> None:
    n, seed, steps = 3, 11, 2 * SHORT.n_steps + 15
    kw = dict(KW, relevance_ratio=0.4) if system.startswith("multi") else dict(KW)
    if system == "multi_agent_features":  # the agents' observations differ: agent_id, own_prev_action
        system = "multi"
        kw["observation"] = [*KW["observation"], "agent_id", "own_prev_action"]
    if system.endswith("_cycle_mix"):  # cycles of different lengths: the vehicles' episodes end apart
        system = system.removesuffix("_cycle_mix")
        kw["cycle"] = [SHORT, cycles.load("us06").segment(40, 65)]
        kw["observation"] = [*KW["observation"], "progress"]
    env = make_torchrl_env(system, num_envs=n, seed=seed, **kw)
    refs = _reference_envs(system, n, seed, **kw)
    if system != "multi":
        for r, _ in refs:
            r.set_info_dict_reader(__import__("phev_marl.train.learners", fromlist=["x"])._float_info_reader(
                list(INFO_KEYS)))
    td = env.reset()
    ref_tds = [r.reset(seed=s) for r, s in refs]
    for i in range(n):
        _compare(td, ref_tds, system, i)
    if isinstance(kw["cycle"], list):
        assert len(set(env.core.episode_steps.tolist())) == 2  # both cycles drawn: the episodes end apart
    rng = np.random.default_rng(0)
    akey = ("agents", "action") if system == "multi" else "action"
    for t in range(steps):
        act = _actions(rng, system, n)
        td.set(akey, act)
        out = env.step(td)
        ref_out = []
        for i, (r, _) in enumerate(refs):
            ref_tds[i].set(akey, act[i])
            ref_out.append(r.step(ref_tds[i]))
        nxt = out["next"]
        for i in range(n):
            _compare(nxt, [o["next"] for o in ref_out], system, i)
        # Auto-reset of finished vehicles, and at t == 20 a partial reset of vehicle 1 mid-episode.
        td = step_mdp(out)
        ref_tds = [step_mdp(o) for o in ref_out]
        mask = nxt["done"].reshape(n).clone()
        if t == 20:
            mask[1] = True
        if mask.any():
            before = [float(x) for x in env.core.soc]
            td.set("_reset", mask.reshape(n, 1))
            td = env.reset(td)
            for i in range(n):
                if mask[i]:
                    ref_tds[i] = refs[i][0].reset()
                else:
                    assert float(env.core.soc[i]) == before[i]  # a reset leaves the others untouched
            for i in range(n):
                _compare(td, ref_tds, system, i)


@pytest.mark.parametrize("system", ["multi", "single", "joint"])
def test_check_env_specs_on_every_batched_env(system: str) -> None:
    kw = dict(KW, relevance_ratio=0.2) if system == "multi" else dict(KW)
    check_env_specs(make_torchrl_env(system, num_envs=4, seed=0, **kw))
    check_env_specs(make_torchrl_env(system, num_envs=4, seed=0, info_keys=(), **kw))


def test_batched_keys_equal_pettingzoo_wrapper_keys() -> None:
    env = make_torchrl_env("multi", num_envs=2, seed=0, cycle=SHORT)
    ref = PettingZooWrapper(multimode_phev_v0.parallel_env(cycle=SHORT), group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
                            use_mask=False, categorical_actions=False, done_on_any=False)
    for spec in ("full_observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        a, b = getattr(env, spec), getattr(ref, spec)
        assert set(a.keys(True, True)) == set(b.keys(True, True)), spec
        for key in b.keys(True, True):
            assert a[key].shape == torch.Size([2]) + b[key].shape, (spec, key)
            assert a[key].dtype == b[key].dtype, (spec, key)


def test_same_seed_same_episodes_and_phase_orders_differ_across_vehicles() -> None:
    a = make_torchrl_env("multi", num_envs=16, seed=3, initial_soc=(0.25, 0.3))
    b = make_torchrl_env("multi", num_envs=16, seed=3, initial_soc=(0.25, 0.3))
    torch.manual_seed(0)
    ra = a.rollout(30)
    torch.manual_seed(0)
    rb = b.rollout(30)
    assert (ra == rb).all()
    assert len(set(a.core.variant.tolist())) > 1  # phase orders differ across vehicles
    socs = a.core.initial_soc
    assert np.all((socs >= 0.25) & (socs <= 0.3)) and len(set(socs.tolist())) == 16
    c = make_torchrl_env("multi", num_envs=16, seed=4, initial_soc=(0.25, 0.3))
    c.reset()
    assert not np.array_equal(c.core.initial_soc, a.core.initial_soc)


def test_reset_redraws_phase_order_per_vehicle() -> None:
    core = BatchedCore(8)
    rngs = [np.random.default_rng(s) for s in range(8)]
    core.reset(np.arange(8), rngs)
    first = core.variant.copy()
    seen = {int(v) for v in first}
    for _ in range(3):
        core.reset(np.arange(8), rngs)
        seen |= {int(v) for v in core.variant}
    assert len(seen) > 8
    names = {core.cycle_of(i).name for i in range(8)}
    assert all(name.startswith("learning[") for name in names)


def test_cycle_mix_draws_every_entry_and_each_episode_drives_its_own_cycle() -> None:
    mix = ["learning", "us06", SHORT]
    core = BatchedCore(300, cycle=mix)
    rngs = [np.random.default_rng(s) for s in range(300)]
    core.reset(np.arange(300), rngs)
    names = [core.cycle_of(i).name for i in range(300)]
    learning = sum(name.startswith("learning[") for name in names)
    us06, short = names.count("us06"), names.count(SHORT.name)
    assert learning + us06 + short == 300 and min(learning, us06, short) > 70  # uniform: 100 each expected
    assert len({name for name in names if name.startswith("learning[")}) > 5  # learning orders reshuffled too
    for i in range(300):
        assert core.episode_steps[i] == core.cycle_of(i).n_steps
    # After SHORT's 40 steps its vehicles' episodes end, at SHORT's distance; the others drive on.
    for _ in range(SHORT.n_steps):
        core.advance(np.zeros(300), np.zeros(300))
    is_short = np.array([name == SHORT.name for name in names])
    assert core.done[is_short].all() and not core.done[~is_short].any()
    dist = core.info_arrays(["distance_km"])["distance_km"]
    np.testing.assert_allclose(dist[is_short], SHORT.distance_km, rtol=1e-12)
    with pytest.raises(ValueError, match="outside its episode"):
        core.advance(np.zeros(300), np.zeros(300))


def test_a_mix_of_one_cycle_is_that_cycle() -> None:
    """A one-entry mix draws nothing more than the plain cycle: the same seed gives the same episodes."""
    for cycle in ("learning", SHORT):
        a, b = BatchedCore(4, cycle=cycle, initial_soc=(0.25, 0.3)), BatchedCore(4, cycle=[cycle], initial_soc=(0.25, 0.3))
        for core in (a, b):
            core.reset(np.arange(4), [np.random.default_rng(s) for s in range(4)])
        assert a.variant.tolist() == b.variant.tolist() and a.initial_soc.tolist() == b.initial_soc.tolist()


def test_soc_ref_offset_opens_each_episode_off_its_target() -> None:
    """soc_ref_offset=d: each episode's target is its initial SoC plus U(-d, d), drawn after the initial
    SoC (so d = 0 draws nothing more); the soc feature shows the deviation; a fixed soc_ref refuses it."""
    core = BatchedCore(200, initial_soc=(0.25, 0.3), soc_ref_offset=0.02)
    plain = BatchedCore(200, initial_soc=(0.25, 0.3))
    for c in (core, plain):
        c.reset(np.arange(200), [np.random.default_rng(s) for s in range(200)])
    np.testing.assert_array_equal(core.initial_soc, plain.initial_soc)  # same draws before the offset
    np.testing.assert_array_equal(plain.soc_ref, plain.initial_soc)
    off = core.soc_ref - core.initial_soc
    assert np.all(np.abs(off) <= 0.02) and off.min() < -0.015 and off.max() > 0.015
    np.testing.assert_allclose(core.observe()[:, 1], np.clip(-off / 0.1, -1, 1), rtol=1e-6)
    with pytest.raises(ValueError, match="soc_ref_offset"):
        BatchedCore(1, soc_ref=0.3, soc_ref_offset=0.01)


def test_bad_cycle_mixes_are_rejected() -> None:
    with pytest.raises(ValueError, match="cycle is an empty list"):
        BatchedCore(2, cycle=[])
    with pytest.raises(ValueError, match=r"cycle\[1\]: .*atlantis"):
        BatchedCore(2, cycle=["learning", "atlantis"])


def test_bad_batched_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="system must be one of"):
        make_torchrl_env("triple")
    with pytest.raises(ValueError, match="relevance_ratio applies to system='multi' only"):
        make_torchrl_env("joint", relevance_ratio=0.3)
    with pytest.raises(ValueError, match="mg2_soc_term applies to system='multi' only"):
        make_torchrl_env("single", mg2_soc_term=True)
    with pytest.raises(ValueError, match="unknown info_keys"):
        make_torchrl_env("multi", info_keys=["speed"])
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        make_torchrl_env("multi", num_envs=0)
    env = make_torchrl_env("multi", num_envs=2, seed=0, cycle=SHORT)
    td = env.reset()
    td["agents", "action"] = torch.tensor([[[0.0], [float("nan")]], [[0.0], [0.0]]])
    with pytest.raises(ValueError, match=r"agent 'mg2' \(vehicle 0\)"):
        env.step(td)
    assert env.core.k.tolist() == [0, 0] and env.core.n_clipped.tolist() == [0, 0]  # a rejected step changes nothing


# -- Gymnasium vector envs -------------------------------------------------------------------


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("env_id", list(GYM_IDS.values()))
def test_native_vector_env_equals_sync_vector_env(env_id: str, mode: gym.vector.AutoresetMode) -> None:
    n = 3
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **KW)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **KW)
    assert native.metadata["autoreset_mode"] == mode == sync.metadata["autoreset_mode"]
    assert native.single_observation_space == sync.single_observation_space
    assert native.single_action_space == sync.single_action_space
    assert native.observation_space == sync.observation_space and native.action_space == sync.action_space
    assert data_equivalence(native.reset(seed=5), sync.reset(seed=5))
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(2 * SHORT.n_steps + 10):
        act = rng.uniform(-1.2, 1.2, size=native.action_space.shape).astype(np.float32)
        a, b = native.step(act), sync.step(act)
        assert native.observation_space.contains(a[0])
        assert data_equivalence(a[:4], b[:4], exact=True)
        info_a, info_b = a[4], b[4]
        assert set(info_a) == set(info_b)
        for key in info_b:
            if key == "final_obs":
                for x, y in zip(info_a[key], info_b[key]):
                    assert (x is None and y is None) or np.array_equal(x, y)
            elif key == "final_info":
                assert set(info_a[key]) == set(info_b[key])
                for k2 in info_b[key]:
                    np.testing.assert_allclose(info_a[key][k2], info_b[key][k2], rtol=1e-12, atol=1e-9, err_msg=k2)
            else:
                np.testing.assert_allclose(info_a[key], info_b[key], rtol=1e-12, atol=1e-9, err_msg=key)
        ends += int(np.sum(a[3]))
    assert ends == 2 * n  # two auto-resets of every vehicle
    mask = np.array([False, True, False])
    masked, sync_masked = native.reset(options={"reset_mask": mask}), sync.reset(options={"reset_mask": mask.copy()})
    assert masked[0].shape == (n, native.single_observation_space.shape[0])
    np.testing.assert_array_equal(masked[0][mask], sync_masked[0][mask])
    act = np.zeros(native.action_space.shape, np.float32)
    assert data_equivalence(native.step(act)[:4], sync.step(act)[:4], exact=True)  # the pending resets are kept


def test_native_vector_env_default_is_next_step_and_rejects_other_modes() -> None:
    envs = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, cycle=SHORT)  # vector_entry_point
    assert type(envs.unwrapped).__name__ == "MultiModePHEVJointVectorEnv"
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP  # Gymnasium's default
    same = gym.make_vec("phev_marl/MultiModePHEV-Single-v0", num_envs=2, cycle=SHORT, autoreset_mode="SameStep")
    assert same.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    for bad in ("next", gym.vector.AutoresetMode.DISABLED):
        with pytest.raises(ValueError, match="autoreset_mode must be AutoresetMode.NEXT_STEP or"):
            gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, cycle=SHORT, autoreset_mode=bad)


def test_vector_env_works_with_gymnasium_normalize_and_flatten_observation() -> None:
    """Gymnasium's vector observation wrappers accept only NEXT_STEP; normalised over two cycle ends,
    the running mean is that of every observation the vehicles saw (the reset ones included)."""
    envs = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, cycle=SHORT)
    plain = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, cycle=SHORT)
    wrapped = gym.wrappers.vector.NormalizeObservation(gym.wrappers.vector.FlattenObservation(envs))
    wrapped.reset(seed=0)
    seen = [plain.reset(seed=0)[0]]
    ends = 0
    for _ in range(2 * SHORT.n_steps + 2):
        act = np.zeros((2, 2), np.float32)
        obs, _, term, trunc, _ = wrapped.step(act)
        raw = plain.step(act)[0]
        seen.append(raw)
        ends += int(np.sum(term | trunc))
        assert np.all(np.isfinite(obs))
    assert ends == 4
    np.testing.assert_allclose(wrapped.obs_rms.mean, np.concatenate(seen).mean(axis=0), rtol=1e-5, atol=1e-6)


def test_vector_env_works_with_gymnasium_vector_wrappers() -> None:
    envs = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        cycle=SHORT)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs.reset(seed=0)
    info = {}
    for _ in range(SHORT.n_steps):
        _, _, _, _, info = envs.step(np.zeros((2, 2), np.float32))
    assert info["_episode"].all() and np.all(info["episode"]["l"] == SHORT.n_steps)


def test_vector_env_rejects_bad_actions() -> None:
    envs = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        cycle=SHORT)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(2, 2\)"):
        envs.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="numeric array"):
        envs.step(np.array([["a", "b"], ["c", "d"]]))


def test_pettingzoo_parallel_seed_test_passes() -> None:
    parallel_seed_test(lambda: multimode_phev_v0.parallel_env(cycle=SHORT, initial_soc=(0.25, 0.35)))
