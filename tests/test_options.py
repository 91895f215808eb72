"""The env's options: one EnvOptions for every view and the training config, its presets, the rule for
older files, and one set of driving rules for the env and every learned controller."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from phev_marl import cycles
from phev_marl.envs import EnvOptions, make_torchrl_env, multimode_phev_v0
from phev_marl.envs.gym_envs import MultiModePHEVJointEnv, MultiModePHEVSingleEnv
from phev_marl.envs.options import OPTION_NAMES, PRESETS, EnvArgumentError, make_options
from phev_marl.sim import simulate

ROOT = Path(__file__).resolve().parents[1]


def _trained_options(overrides: tuple[str, ...] = ()) -> EnvOptions:
    from phev_marl.train.config import default_config, env_options

    return env_options(default_config(list(overrides)))


def test_every_view_with_no_options_builds_the_env_phev_marl_train_trains() -> None:
    trained = _trained_options()
    assert trained == EnvOptions()
    assert multimode_phev_v0.parallel_env().options == trained
    assert gym.make("phev_marl/MultiModePHEV-Single-v0").unwrapped.options == trained
    assert gym.make("phev_marl/MultiModePHEV-Joint-v0").unwrapped.options == trained
    vec = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.unwrapped.core.options == trained
    assert make_torchrl_env("multi", num_envs=3).options == trained
    assert make_torchrl_env("single", num_envs=2).options == trained


def test_presets_and_overrides_reach_every_view() -> None:
    paper = EnvOptions.preset("paper")
    assert _trained_options(("env=paper",)) == paper  # the config's env=paper is the same preset
    assert _trained_options(("preset=paper",)) == paper
    env = multimode_phev_v0.parallel_env(preset="paper", relevance_ratio=0.4)
    assert env.options == paper.replace(relevance_ratio=0.4) and env.core.relevance_ratio == 0.4
    assert env.observation_space("mg1").shape == (2,)  # the paper's [t_dem, soc]
    single = gym.make("phev_marl/MultiModePHEV-Single-v0", preset="paper", alpha=0.2).unwrapped
    assert single.options == paper.replace(alpha=0.2)
    assert make_torchrl_env("joint", num_envs=2, options=paper).options == paper
    assert multimode_phev_v0.parallel_env(paper, beta_low=5.0).options.beta_low == 5.0
    # The paper preset is the paper: its observation, rewards and rules, no ceiling.
    assert (paper.observation, paper.soc_shaping, paper.beta_high, paper.equivalence_factor,
            paper.reward_includes_motor_losses, paper.mg1_start_threshold, paper.mg1_min_load, paper.mg1_min_on_s,
            paper.charge_ceiling) == (("t_dem", "soc"), 0.0, 0.0, 1.0, False, 0.02, 0.0, 0, None)


@pytest.mark.parametrize("make, match", [
    (lambda: multimode_phev_v0.parallel_env(relevance_rato=0.4), r"'relevance_rato' is not an env option; did you mean 'relevance_ratio'"),
    (lambda: multimode_phev_v0.parallel_env(preset="papr"), r"unknown preset 'papr'; choose one of \['default', 'paper'\]"),
    (lambda: multimode_phev_v0.parallel_env(EnvOptions(), preset="paper"), "give options= or preset=, not both"),
    (lambda: multimode_phev_v0.parallel_env({"alpha": 0.1}), "options must be a phev_marl.envs.EnvOptions"),
    (lambda: MultiModePHEVSingleEnv(relevance_ratio=0.4), "relevance_ratio is not an option of the Single env"),
    (lambda: MultiModePHEVJointEnv(mg2_soc_term=True), "mg2_soc_term is not an option of the Joint env"),
    (lambda: make_torchrl_env("single", relevance_ratio=0.3), "relevance_ratio applies to system='multi' only"),
    (lambda: EnvOptions(alpha=0.0), r"alpha must be > 0.0, got 0.0"),
    (lambda: EnvOptions(soc_ref=0.3, soc_ref_offset=0.01), "set one of them"),
    (lambda: EnvOptions(charge_ceiling=0.5), "charge_ceiling must be <= 0.1"),
    (lambda: EnvOptions(mg1_min_on_s=2.5), "mg1_min_on_s must be an integer"),
])
def test_bad_options_are_rejected_naming_the_option(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_an_option_error_names_the_option() -> None:
    with pytest.raises(EnvArgumentError) as info:
        EnvOptions(beta_low=-1.0)
    assert info.value.argument == "beta_low"


def test_each_default_is_written_once_and_the_config_group_is_generated_from_the_options() -> None:
    """The env group's keys are EnvOptions' fields plus the trainer's backend and num_envs, with EnvOptions'
    defaults; no YAML of conf/ restates an env option's value except the presets that change them."""
    from phev_marl.train.config import TRAINER_ENV_KEYS, default_config

    env = default_config().env
    assert list(env) == [*OPTION_NAMES, *TRAINER_ENV_KEYS]
    assert {k: env[k] for k in OPTION_NAMES} == {k: (list(v) if isinstance(v, tuple) else v)
                                                  for k, v in EnvOptions().to_dict().items()}
    group = (ROOT / "conf" / "env" / "multimode_phev.yaml").read_text()
    body = [line for line in group.splitlines() if line.strip() and not line.lstrip().startswith(("#", "-"))]
    assert body == ["defaults:"], body  # only the defaults list: every value comes from EnvOptions
    # No config file sets an env option to its default value (a second copy of a default).
    defaults = EnvOptions().to_dict()
    for path in (ROOT / "conf").rglob("*.yaml"):
        text = path.read_text()
        for name, value in defaults.items():
            if isinstance(value, (bool, float, int)) and value is not None:
                shown = str(value).lower() if isinstance(value, bool) else str(value)
                assert not re.search(rf"^\s*(env\.)?{name}:\s*{re.escape(shown)}\s*(#|$)", text, re.M), (path, name)


def test_every_option_has_a_meaning_a_unit_and_a_config_type() -> None:
    for f in dataclasses.fields(EnvOptions):
        assert f.metadata["doc"] and f.metadata["unit"] and "hydra_type" in f.metadata, f.name
    assert set(PRESETS["paper"]) <= set(OPTION_NAMES)


def test_options_round_trip_and_older_files_take_the_behaviour_of_then() -> None:
    opts = EnvOptions.preset("paper", cycle=["learning", "us06"], initial_soc_range=(0.25, 0.3), charge_ceiling=0.01)
    assert EnvOptions.from_dict(opts.to_dict()) == opts
    # A file written before charge_ceiling and mg1_min_on_s existed: they were off then.
    old = {k: v for k, v in EnvOptions().to_dict().items() if k not in ("charge_ceiling", "mg1_min_on_s",
                                                                         "charge_ceiling_in_training")}
    read = EnvOptions.from_dict({**old, "backend": "batched", "num_envs": 64})
    assert read.charge_ceiling is None and read.mg1_min_on_s == 0 and read.mg1_start_threshold == 0.1
    with pytest.raises(EnvArgumentError, match="must be a mapping"):
        EnvOptions.from_dict(["alpha"])


def test_as_driven_applies_the_supervisors_ceiling_in_the_env() -> None:
    opts = EnvOptions()
    assert opts.charge_ceiling == 0.012 and opts.env_charge_ceiling is None  # the training env: no ceiling
    driven = opts.as_driven()
    assert driven.env_charge_ceiling == 0.012 and multimode_phev_v0.parallel_env(driven).core.charge_ceiling == 0.012
    assert EnvOptions.preset("paper").as_driven() == EnvOptions.preset("paper")


# -- one set of driving rules: the env drives as the exported controller does ------------------------


def _exported_policy(system: str, options: EnvOptions, tmp_path: Path, seed: int):
    torch = pytest.importorskip("torch")
    from phev_marl.control import ExportedPolicy
    from phev_marl.sim.vehicle import load_vehicle
    from phev_marl.train.export import export_controller
    from phev_marl.train.policy import PolicyController

    torch.manual_seed(seed)
    n_in = sum({"prev_actions": 2}.get(name, 1) for name in options.observation)
    n_out = 1 if system == "multi" else (1 if system == "single" else 2)
    nets = [torch.nn.Sequential(torch.nn.Linear(n_in, 16), torch.nn.ReLU(), torch.nn.Linear(16, n_out))
            for _ in range(2 if system == "multi" else 1)]
    for net in nets:  # wide actions: the engine starts, charges and stops, so every rule acts
        torch.nn.init.normal_(net[0].weight, std=3.0)
        torch.nn.init.normal_(net[2].weight, std=0.5)
    cols = 1 if system == "single" else 2
    ctrl = PolicyController(nets, system, options, torch.full((cols,), -1.0), torch.full((cols,), 1.0))
    path = export_controller(ctrl, "numpy", tmp_path / f"{system}.npz", load_vehicle(), "immd_phev")
    return ExportedPolicy.load(path)


@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("system", ["multi", "single", "joint"])
def test_env_and_exported_controller_drive_bit_for_bit(preset: str, system: str, tmp_path) -> None:
    """For every preset and system, the env driven by an exported policy's actions (on the env's own
    observations) and ``simulate`` driving the exported policy give the same SoC after every step, the
    same engine starts and the same fuel, bit for bit: one set of driving rules (DrivingRules) and one
    observation builder. The env applies the supervisor's ceiling (as_driven), as the controller does."""
    options = EnvOptions.preset(preset).as_driven()
    policy = _exported_policy(system, options, tmp_path, seed=3)
    cyc = cycles.load("us06").segment(0, 400)
    if system == "multi":
        env = multimode_phev_v0.parallel_env(options, cycle=cyc, initial_soc=0.27)
    elif system == "single":
        env = MultiModePHEVSingleEnv(options, cycle=cyc, initial_soc=0.27)
    else:
        env = MultiModePHEVJointEnv(options, cycle=cyc, initial_soc=0.27)
    obs, _ = env.reset(seed=0)
    socs, done = [], False
    while not done:
        x = (obs["mg1"] if system == "multi" else obs)[None, :]
        a = policy.actions(x).astype(np.float32)[0]
        if system == "multi":
            obs, _, _, trunc, infos = env.step({"mg1": a[:1], "mg2": a[1:]})
            info, done = infos["mg1"], trunc["mg1"]
        else:
            obs, _, _, done, info = env.step(a[:1] if system == "single" else a)
        socs.append(info["soc"])
    res = simulate(policy, cyc, 0.27, record=["soc"])
    np.testing.assert_array_equal(np.asarray(res.trace["soc"]).ravel(), socs)
    assert res.summary["engine_starts"] == info["engine_starts"] > 0
    assert res.summary["fuel_total_g"] == info["fuel_total_g"]
    assert res.summary["soc_end"] == info["soc"]


def test_the_options_table_of_docs_env_md_is_generated_from_envoptions() -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, str(ROOT / "docs" / "tools" / "options_table.py"), "--check"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
