"""The env taken unchanged by other libraries: TorchRL's PettingZooWrapper, SuperSuit and skrl."""

from __future__ import annotations

import numpy as np
import pytest

from phev_marl import cycles
from phev_marl.envs import INFO_KEYS, multimode_phev_v0

SHORT = cycles.load("udds").segment(0, 60)  # 60 steps


# -- TorchRL -----------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")  # 1.27 works (guides)
@pytest.mark.parametrize("group_map_name", ["ALL_IN_ONE_GROUP", "ONE_GROUP_PER_AGENT"])
def test_torchrl_wrapper_specs_and_rollout_with_auto_reset(group_map_name: str) -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType, check_env_specs

    group_map = getattr(MarlGroupMapType, group_map_name)
    env = PettingZooWrapper(multimode_phev_v0.parallel_env(cycle=SHORT), group_map=group_map,
                            use_mask=False, categorical_actions=False, seed=0)
    check_env_specs(env, seed=0)
    groups = {"agents": ["mg1", "mg2"]} if group_map_name == "ALL_IN_ONE_GROUP" else {"mg1": ["mg1"], "mg2": ["mg2"]}
    assert env.group_map == groups
    for group, agents in groups.items():
        assert env.full_action_spec[group, "action"].shape == (len(agents), 1)
        assert set(env.observation_spec[group, "info"].keys()) == set(INFO_KEYS)

    steps = 2 * SHORT.n_steps + 5  # through one end of cycle, an auto-reset and a second end
    td = env.rollout(steps, break_when_any_done=False)
    assert td.batch_size == (steps,)
    done = td["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [SHORT.n_steps - 1, 2 * SHORT.n_steps - 1]
    for group in groups:
        truncated = td["next", group, "truncated"]
        terminated = td["next", group, "terminated"]
        assert not terminated.any()
        assert truncated[SHORT.n_steps - 1].all() and truncated.sum() == 2 * len(groups[group])
        fuel = td["next", group, "info", "fuel_g"][:, 0]
        # the episode's fuel restarts from 0 after the auto-reset
        assert fuel[SHORT.n_steps] <= fuel[SHORT.n_steps - 1]
        assert torch.equal(td[group, "observation"][SHORT.n_steps], td[group, "observation"][0])
        rewards = td["next", group, "reward"]
        assert rewards.shape == (steps, len(groups[group]), 1) and torch.isfinite(rewards).all()


# -- SuperSuit ---------------------------------------------------------------------------------


def test_supersuit_wrappers_step_through_an_episode() -> None:
    ss = pytest.importorskip("supersuit")
    base = multimode_phev_v0.parallel_env(cycle=SHORT)
    env = ss.clip_actions_v0(base)
    env = ss.frame_stack_v1(env, 3)
    env = ss.dtype_v0(env, np.float32)
    obs, infos = env.reset(seed=0)
    assert obs["mg1"].shape == (3 * base.core.obs_size,)  # three frames stacked
    steps = 0
    while env.agents:
        actions = {agent: env.action_space(agent).sample() * 1.5 for agent in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
        assert env.observation_space("mg1").contains(obs["mg1"])
    assert steps == SHORT.n_steps and all(truncations.values())
    assert infos["mg1"]["action_clipped"] == 0.0  # clip_actions_v0 clipped before the env saw them


def test_supersuit_vector_env_steps_through_an_episode() -> None:
    ss = pytest.importorskip("supersuit")
    venv = ss.pettingzoo_env_to_vec_env_v1(multimode_phev_v0.parallel_env(cycle=SHORT))
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (2, 5)  # two agents, the default observation's five features
    ended = 0
    for _ in range(SHORT.n_steps):
        obs, rewards, terminations, truncations, infos = venv.step(np.zeros((2, 1), np.float32))
        ended += int(np.all(truncations))
        assert not np.any(terminations)
    assert ended == 1 and rewards.shape == (2,)


# -- skrl --------------------------------------------------------------------------------------


def test_skrl_pettingzoo_wrapper_steps_through_an_episode() -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("skrl")
    from skrl.envs.wrappers.torch import wrap_env

    env = wrap_env(multimode_phev_v0.parallel_env(cycle=SHORT), wrapper="pettingzoo")
    assert env.possible_agents == ["mg1", "mg2"] and env.max_num_agents == 2
    obs, infos = env.reset()
    assert env.num_agents == 2
    assert obs["mg1"].shape == (1, 5)  # the default observation's five features
    assert env.state_spaces["mg1"].shape == (5,)
    steps = 0
    truncated = {"mg1": torch.zeros(1, 1, dtype=torch.bool)}
    while not truncated["mg1"].all():
        actions = {agent: torch.zeros(1, 1) for agent in env.possible_agents}
        obs, rewards, terminated, truncated, infos = env.step(actions)
        steps += 1
        assert rewards["mg2"].shape == (1, 1) and not terminated["mg1"].any()
    assert steps == SHORT.n_steps
    assert env.state()["mg1"].shape[-1] == 5
