"""Hydra config tree, schemas and validation of the trainer (phev_marl.train.config, conf/).

Composition tests use Hydra's compose API on the shipped tree; the CLI tests run ``phev-marl train``
(in this process through ``phev_marl.cli.main``, once as the console command in a subprocess) and check
that a rejected config exits nonzero, names the key and leaves no run directory (no training started).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from phev_marl.cli import main as cli_main
from phev_marl.train.cli import conf_search_path
from phev_marl.train.config import (ConfigError, TrainConfig, default_config, flatten, register_configs, to_container,
                                    validate)

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
EXPERIMENTS = ("critic_depth", "learning_rate", "ou_noise", "relevance_ratio")


@pytest.fixture()
def hydra_conf():
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        yield
    GlobalHydra.instance().clear()


def _compose(overrides=(), hydra=False):
    return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra)


def test_conf_dir_found_from_source_tree() -> None:
    path = conf_search_path()
    assert path.startswith("pkg://") or (Path(path) / "config.yaml").is_file()


def test_defaults_compose_and_validate(hydra_conf) -> None:
    cfg = _compose()
    validate(cfg)
    assert cfg.agent.system == "multi" and cfg.agent.critic == "independent"
    # The batched default (docs/training.md); the paper's networks, gamma, noise and R_rel.
    assert cfg.env.backend == "batched" and cfg.env.num_envs == 64 and cfg.trainer.frames_per_batch % 64 == 0
    assert cfg.agent.gamma == 0.99 and cfg.agent.batch_size == 1024
    assert cfg.agent.weight_decay == 1e-4 and cfg.agent.actor_depth == 3 and cfg.agent.critic_depth == 3
    assert (cfg.agent.noise.theta, cfg.agent.noise.sigma) == (1e-4, 0.2)
    assert cfg.env.relevance_ratio == 0.2 and cfg.env.initial_soc == 0.28 and cfg.env.cycle == "learning"
    assert list(cfg.trainer.eval_cycles) == ["udds", "wltc"]
    vc = list(cfg.trainer.validation_cycles)  # 12 distinct phase orders of the training cycle
    assert vc[:3] == ["learning_fixed", "learning[3,2,1,0]", "learning[1,3,0,2]"] and len(set(vc)) == 12
    assert all(c == "learning_fixed" or c.startswith("learning[") for c in vc)
    assert list(cfg.trainer.validation_ref_shifts) == [0.0, -0.004, -0.008, -0.012]
    assert cfg.agent.policy_ema_tau == 0.0


def test_paper_preset_is_the_papers_setup(hydra_conf) -> None:
    cfg = _compose(["preset=paper"])
    validate(cfg)
    # Paper Table 2, Groups 1.2 / 2.3 / 3.1, state of eq. 18, unshaped reward, one vehicle, DDPG.
    assert cfg.env.backend == "pettingzoo" and cfg.env.num_envs == 1
    assert list(cfg.env.observation) == ["t_dem", "soc"] and cfg.env.soc_shaping == 0.0
    assert cfg.agent.algorithm == "ddpg" and cfg.agent.batch_size == 64 and cfg.agent.buffer_size == 100_000
    assert (cfg.agent.actor_lr, cfg.agent.critic_lr) == (1e-4, 1e-3)
    assert (cfg.agent.noise.theta, cfg.agent.noise.sigma) == (1e-4, 0.2)
    # eq. 25 and 26 as written, the plain MG1 mapping: none of the learning-quality options of the default
    assert cfg.env.equivalence_factor == 1.0 and not cfg.env.reward_includes_motor_losses
    assert cfg.env.mg1_min_on_s == 0 and not cfg.env.mg2_soc_term and cfg.env.beta_high == 0.0
    assert cfg.env.charge_ceiling is None  # no charge ceiling
    assert list(cfg.trainer.validation_ref_shifts) == [0.0]  # the target is the initial SoC, as in the paper


def test_default_equivalence_factor_is_ecms_tuned_on_the_training_cycle(hydra_conf) -> None:
    """The default ``env.equivalence_factor`` is ECMS's charge-sustaining factor on the training cycle
    (never a test cycle), to the three decimals the config states."""
    from phev_marl.control.ecms import tune_equivalence_factor

    cfg = _compose()
    tuned = tune_equivalence_factor("learning_fixed", float(cfg.env.initial_soc)).equivalence_factor
    assert cfg.env.equivalence_factor == pytest.approx(tuned, abs=5e-4)


def test_pettingzoo_preset_composes_and_validates(hydra_conf) -> None:
    cfg = _compose(["preset=pettingzoo"])
    validate(cfg)
    assert cfg.env.backend == "pettingzoo" and cfg.trainer.updates_per_batch is None


def test_values_live_only_in_the_yaml(hydra_conf) -> None:
    """One source per value: every schema field is MISSING (types only) but the env group's, whose values
    are EnvOptions' defaults (tests/test_options.py), the YAML tree sets every other key, and
    default_config() is what phev-marl train composes."""
    schema = OmegaConf.structured(TrainConfig)

    def leaves(node, prefix=""):
        for key in node:
            if not prefix and key == "env":  # generated from phev_marl.envs.EnvOptions, with its defaults
                continue
            if OmegaConf.is_missing(node, key):
                yield f"{prefix}{key}", True
            elif OmegaConf.is_config(node._get_node(key)):
                yield from leaves(node[key], f"{prefix}{key}.")
            else:
                yield f"{prefix}{key}", False

    flags = dict(leaves(schema))
    assert flags and all(flags.values()), [k for k, missing in flags.items() if not missing]
    composed = _compose()
    assert not OmegaConf.missing_keys(composed)
    for group in ("env", "vehicle", "agent", "trainer", "logger", "preset"):  # every option sets every key
        for option in sorted(p.stem for p in (CONF / group).glob("*.yaml")):
            assert not OmegaConf.missing_keys(_compose([f"{group}={option}"])), f"{group}={option}"
    assert to_container(composed) == to_container(default_config())


@pytest.mark.parametrize("option,system,critic", [("iddpg", "multi", "independent"),
                                                  ("maddpg", "multi", "centralised"),
                                                  ("single", "single", "independent"),
                                                  ("joint", "joint", "independent")])
def test_agent_options(hydra_conf, option, system, critic) -> None:
    cfg = _compose([f"agent={option}"])
    validate(cfg)
    assert (cfg.agent.system, cfg.agent.critic) == (system, critic)


@pytest.mark.parametrize("preset", ["default", "smoke", "quick"])
def test_trainer_presets_compose(hydra_conf, preset) -> None:
    cfg = _compose([f"trainer={preset}"])
    validate(cfg)
    if preset == "smoke":
        frames = cfg.trainer.episodes * cfg.trainer.max_episode_steps
        assert 100 <= frames <= 1000, "smoke must be a few hundred frames"


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_preset_composes(hydra_conf, name) -> None:
    cfg = _compose([f"experiment={name}"], hydra=True)
    assert cfg.hydra.mode.name == "MULTIRUN"
    params = cfg.hydra.sweeper.params
    assert "seed" in params, "every sweep offers a seed axis"
    assert cfg.run_name == name
    # Each job of the sweep composes and validates (the sweeper's own grid, expanded here).
    axes = {k: str(v).split(",") for k, v in params.items()}
    (key, values), = [(k, v) for k, v in axes.items() if k != "seed"]
    for value in values:
        job = _compose([f"experiment={name}", f"{key}={value}"])
        validate(job)


def test_paper_groups(hydra_conf) -> None:
    lr = {"g2_1": (1e-4, 1e-4), "g2_2": (1e-3, 1e-3), "g2_3": (1e-4, 1e-3), "g2_4": (1e-3, 1e-4), "g2_5": (1e-5, 1e-5)}
    for group, (actor, critic) in lr.items():
        cfg = _compose([f"+agent/lr={group}"])
        assert (cfg.agent.actor_lr, cfg.agent.critic_lr) == (actor, critic), group
        assert cfg.agent.critic_depth == 3  # the rest of the agent is untouched
    noise = {"g3_1": (1e-4, 0.2), "g3_2": (1e-4, 0.5), "g3_3": (1e-3, 0.2)}
    for group, (theta, sigma) in noise.items():
        cfg = _compose([f"+agent/noise={group}", "agent.noise.dt=0.1"])
        assert (cfg.agent.noise.theta, cfg.agent.noise.sigma, cfg.agent.noise.dt) == (theta, sigma, 0.1), group
    cfg = _compose(["experiment=critic_depth"], hydra=True)
    assert str(cfg.hydra.sweeper.params["agent.critic_depth"]) == "2,3,4,5,6,7"
    cfg = _compose(["experiment=relevance_ratio"], hydra=True)
    assert [float(x) for x in str(cfg.hydra.sweeper.params["env.relevance_ratio"]).split(",")] == [0, 0.2, 0.4, 0.6, 0.8, 1.0]


@pytest.mark.parametrize("override,key", [
    ("agent.actor_lr=-1e-4", "agent.actor_lr"),
    ("agent.critic_lr=0", "agent.critic_lr"),
    ("env.relevance_ratio=1.5", "env.relevance_ratio"),
    ("env.relevance_ratio=-0.1", "env.relevance_ratio"),
    ("env.relevance_ratio=nan", "env.relevance_ratio"),
    ("agent.critic_depth=0", "agent.critic_depth"),
    ("agent.critic_depth=8", "agent.critic_depth"),
    ("env.cycle=nowhere", "env.cycle"),
    ("env.cycle=[learning,nowhere]", r"env.cycle\[1\]"),
    ("env.cycle=[]", "env.cycle"),
    ("trainer.selection_soc_error_pct=0", "trainer.selection_soc_error_pct"),
    ("trainer.validation_ref_shifts=[]", "trainer.validation_ref_shifts"),
    ("trainer.validation_ref_shifts=[0.0,-0.2]", r"trainer.validation_ref_shifts\[1\]"),
    ("trainer.validation_ref_shifts=[0.0,nan]", r"trainer.validation_ref_shifts\[1\]"),
    ("agent.policy_ema_tau=1.5", "agent.policy_ema_tau"),
    ("env.charge_ceiling=0.5", "env.charge_ceiling"),
    ("env.charge_ceiling=0.002", "env.charge_ceiling"),
    ("trainer.num_threads=0", "trainer.num_threads"),
    ("trainer.num_threads=many", "trainer.num_threads"),
    ("trainer.eval_cycles=[udds,nowhere]", r"trainer.eval_cycles\[1\]"),
    ("agent.system=triple", "agent.system"),
    ("agent.noise.dt=0", "agent.noise.dt"),
    ("vehicle.name=no_such_car", "vehicle.name"),
])
def test_validate_rejects_bad_values(hydra_conf, override, key) -> None:
    cfg = _compose([override])
    with pytest.raises(ConfigError, match=rf"^{key}"):
        validate(cfg)


@pytest.mark.parametrize("override,key", [
    ("+env.foo=1", "env.foo"),
    ("++trainer.bogus=1", "trainer.bogus"),
    ("+agent.noise.kappa=2", "agent.noise.kappa"),
    ("+extra=1", "extra"),
])
def test_validate_rejects_unknown_keys(hydra_conf, override, key) -> None:
    """A key that no schema declares (Hydra's + and ++ add it unchecked) is an error naming it, not ignored."""
    with pytest.raises(ConfigError, match=rf"^{key} is not a config key: nothing reads it"):
        validate(_compose([override]))


def test_num_threads_is_bounded_by_the_cores(hydra_conf, monkeypatch) -> None:
    """trainer.num_threads above the cores this process may use (os.sched_getaffinity) is rejected."""
    from phev_marl import threads

    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    validate(_compose(["trainer.num_threads=3"]))
    validate(_compose(["trainer.num_threads=auto"]))
    with pytest.raises(ConfigError, match=r"^trainer.num_threads must be an integer in \[1, 3\], got 4; at most the 3"):
        validate(_compose(["trainer.num_threads=4"]))


def test_every_number_choice_and_list_of_the_schemas_has_a_rule() -> None:
    """Each field of the agent, trainer and logger schemas but free text and flags declares the rule that
    validate runs on it (its metadata), so that no value goes unchecked."""
    import dataclasses
    import typing

    from phev_marl.train.config import AgentConfig, LoggerConfig, NoiseConfig, TD3Config, TrainerConfig

    unchecked = []
    for schema in (AgentConfig, NoiseConfig, TD3Config, TrainerConfig, LoggerConfig, TrainConfig):
        hints = typing.get_type_hints(schema)
        for f in dataclasses.fields(schema):
            kind = hints[f.name]
            if kind in (bool, str) or dataclasses.is_dataclass(kind) or "check" in f.metadata:
                continue
            unchecked.append(f"{schema.__name__}.{f.name}")
    assert unchecked == []
    assert "check" in dataclasses.fields(LoggerConfig)[0].metadata  # logger.backend: a choice


def test_validate_rejects_ref_shifts_with_a_fixed_target(hydra_conf) -> None:
    cfg = _compose(["env.soc_ref=0.28", "trainer.validation_ref_shifts=[0.0,-0.004]"])
    with pytest.raises(ConfigError, match=r"^trainer.validation_ref_shifts=.*env.soc_ref=0.28 fixes it"):
        validate(cfg)
    validate(_compose(["env.soc_ref=0.28", "trainer.validation_ref_shifts=[0.0]"]))


def test_validate_rejects_centralised_single_agent(hydra_conf) -> None:
    with pytest.raises(ConfigError, match=r"agent.critic=centralised needs agent.system=multi"):
        validate(_compose(["agent=single", "agent.critic=centralised"]))


@pytest.mark.parametrize("override,key", [
    ("env.relevance_ratio=abc", "env.relevance_ratio"),
    ("agent.critic_depth=deep", "agent.critic_depth"),
    ("trainer.episodes=1.5", "trainer.episodes"),
])
def test_wrong_types_fail_at_composition(hydra_conf, override, key) -> None:
    with pytest.raises(ConfigCompositionException) as info:
        _compose([override])
    assert key in str(info.value) or key in str(info.value.__cause__)


def test_config_error_is_value_error() -> None:
    assert issubclass(ConfigError, ValueError)
    cfg = default_config()
    cfg.env.relevance_ratio = math.inf
    with pytest.raises(ValueError, match=r"env.relevance_ratio: relevance_ratio must be finite"):
        validate(cfg)


def test_flatten_for_hparams() -> None:
    flat = flatten(to_container(default_config()))
    assert flat["agent.noise.theta"] == 1e-4
    assert flat["trainer.eval_cycles"] == "['udds', 'wltc']"
    assert all(isinstance(v, (bool, int, float, str)) for v in flat.values())


# -- the CLI rejects bad configs before any work --------------------------------------------------


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "phev_marl.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("override,key", [
    ("env.relevance_ratio=abc", "env.relevance_ratio"),
    ("env.relevance_ratio=1.5", "env.relevance_ratio"),
    ("agent.actor_lr=-0.001", "agent.actor_lr"),
    ("agent.critic_depth=0", "agent.critic_depth"),
    ("env.cycle=atlantis", "env.cycle"),
    ("+env.foo=1", "env.foo is not a config key"),
    ("++trainer.bogus=1", "trainer.bogus is not a config key"),
    ("trainer.num_threads=10000", "trainer.num_threads must be an integer in [1, "),
])
def test_cli_rejects_bad_config_before_training(tmp_path, monkeypatch, capfd, override, key) -> None:
    monkeypatch.chdir(tmp_path)
    run_dir = tmp_path / "run"
    assert cli_main(["train", override, f"hydra.run.dir={run_dir}", "trainer=smoke"]) != 0
    out, err = capfd.readouterr()
    assert key in err, err
    assert not run_dir.exists() or not any(run_dir.iterdir()), "a rejected config must leave no run content"
    assert "Initialized LazyTensorStorage" not in err + out, "training must not start"


def test_cli_resume_without_checkpoint_is_rejected(tmp_path) -> None:
    """The console command in a process of its own: exit code 2 and the key named on stderr."""
    run_dir = tmp_path / "run"
    proc = _cli(["train", "trainer=smoke", "trainer.resume=true", f"hydra.run.dir={run_dir}"], tmp_path)
    assert proc.returncode == 2
    assert "trainer.resume" in proc.stderr


def test_cli_evaluate_rejects_missing_run_dir(tmp_path, capsys) -> None:
    assert cli_main(["evaluate", f"run_dir={tmp_path / 'nothing'}", "cycle=wltc"]) == 2
    err = capsys.readouterr().err
    assert "nothing" in err and "run dir" in err
    assert cli_main(["evaluate", f"run_dir={tmp_path}", "speed=3"]) == 2
    assert "unknown key 'speed'" in capsys.readouterr().err


def test_help_offers_no_schema_as_an_option(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli_main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    assert "_schema" not in out
    assert "agent: iddpg, joint, maddpg, single" in out
    assert "trainer: default, quick, smoke, study_quick" in out


@pytest.mark.parametrize("launcher", ["submitit_local", "submitit_slurm"])
def test_submitit_folder_has_no_literal_job_id_folder(hydra_conf, launcher) -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    from phev_marl.train.config import SUBMITIT_FOLDER

    cfg = _compose([f"hydra/launcher={launcher}"], hydra=True)
    folder = OmegaConf.to_container(cfg.hydra.launcher, resolve=False)["submitit_folder"]
    assert folder == SUBMITIT_FOLDER == "${hydra.sweep.dir}/.submitit"
    assert cfg.hydra.launcher._target_.endswith("LocalLauncher" if launcher == "submitit_local" else "SlurmLauncher")
