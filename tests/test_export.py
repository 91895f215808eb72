"""Policy export (``phev-marl export``) and :class:`phev_marl.control.ExportedPolicy`.

Every system (multi with independent and centralised critics, single, joint; DDPG and TD3) exports to
every format, and the exported policy gives the trained controller's actions on a whole UDDS drive to
float32 round-off; the numpy format runs without torch (checked in a subprocess).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from phev_marl.control import ExportedPolicy
from phev_marl.control.exported import SHA_KEY, arrays_sha256
from phev_marl.sim import load_vehicle, simulate
from phev_marl.train.export import export_controller, export_main
from phev_marl.train.learners import build_learner
from phev_marl.train.policy import controller_from_learner, load_controller
from phev_marl.train.trainer import Trainer

from test_train import tiny_cfg

REPO = Path(__file__).resolve().parents[1]
ALL_FEATURES = ["t_dem", "soc", "speed", "accel", "prev_actions", "progress", "engine_on"]
SUFFIX = {"numpy": ".npz", "onnx": ".onnx", "torchscript": ".pt"}
ACTION_TOL = 1e-6  # float32 round-off of actions in [-1, 1] (a few ulp after 4 layers and a tanh)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _formats() -> list[str]:
    fmts = ["numpy", "torchscript"]
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        pass
    else:
        fmts.append("onnx")
    return fmts


class _Recorder:
    """Wraps a learned controller: records each step's observation and env action."""

    def __init__(self, inner) -> None:
        self.inner, self.obs, self.actions = inner, [], []

    def reset(self, n, cycle, vehicle) -> None:
        self.inner.reset(n, cycle, vehicle)

    def __call__(self, obs):
        self.obs.append(self.inner.observe(obs))
        u = self.inner(obs)
        self.actions.append(self.inner._prev.copy())
        return u


def _reference(ref, cycle: str = "udds") -> tuple[list[np.ndarray], np.ndarray, dict]:
    """The trained controller's drive: each step's observation, its actions, the summary."""
    rec = _Recorder(ref)
    res = simulate(rec, cycle, 0.28)
    return rec.obs, np.concatenate(rec.actions), res.summary


def _check_same_policy(reference, exported: ExportedPolicy, cycle: str = "udds") -> None:
    """Open loop (the reference's observations of a whole drive) and closed loop (each drives itself)."""
    obs, want, summary = reference
    got = np.concatenate([exported.act(o) for o in obs])
    assert np.abs(got - want).max() <= ACTION_TOL
    batched = exported.act(np.concatenate(obs))  # every step of the drive in one batch
    assert np.abs(batched - want).max() <= ACTION_TOL
    res = simulate(exported, cycle, 0.28)
    for key in ("fuel_total_corrected_l_per_100km", "soc_end", "engine_starts_per_km"):
        assert res.summary[key] == pytest.approx(summary[key], rel=1e-5, abs=1e-7), key


@pytest.mark.parametrize("system,critic,algorithm,activation", [
    ("multi", "independent", "ddpg", "relu"), ("multi", "centralised", "ddpg", "tanh"),
    ("multi", "independent", "td3", "elu"), ("single", "independent", "ddpg", "leaky_relu"),
    ("joint", "independent", "td3", "relu")])
def test_every_system_exports_to_every_format_and_acts_as_trained(tmp_path, system, critic, algorithm,
                                                                  activation) -> None:
    cfg = tiny_cfg("batched", **{"agent.system": system, "agent.critic": critic, "agent.algorithm": algorithm,
                                 "agent.activation": activation, "env.observation": ALL_FEATURES})
    learner = build_learner(cfg, seed=1)
    learner.env.close()
    ctrl = controller_from_learner(learner)
    vehicle = load_vehicle()
    reference = _reference(ctrl)
    for fmt in _formats():
        path = export_controller(ctrl, fmt, tmp_path / f"policy{SUFFIX[fmt]}", vehicle, "immd_phev")
        policy = ExportedPolicy.load(path)
        assert policy.format == fmt and policy.system == system
        assert policy.n_features == 8  # prev_actions has two entries
        _check_same_policy(reference, policy)


def test_an_export_keeps_the_braking_soc_feature(tmp_path) -> None:
    """A policy trained with env.braking_soc exports it in its metadata and builds the same soc feature
    (the SoC plus what a stop from the current speed returns): the same actions and drive."""
    cfg = tiny_cfg("batched", **{"env.braking_soc": True, "env.observation": ALL_FEATURES})
    learner = build_learner(cfg, seed=2)
    learner.env.close()
    ctrl = controller_from_learner(learner)
    assert ctrl.braking_soc
    path = export_controller(ctrl, "numpy", tmp_path / "policy.npz", load_vehicle(), "immd_phev")
    policy = ExportedPolicy.load(path)
    assert policy.braking_soc and policy.meta["env_options"]["braking_soc"] is True
    _check_same_policy(_reference(ctrl), policy)


def test_an_export_keeps_the_charge_ceiling(tmp_path) -> None:
    """A policy trained with env.charge_ceiling exports it and drives with it (the same drive); the
    ceiling binds on this drive, so a file that dropped it would drive differently (the test can fail)."""
    learner = build_learner(tiny_cfg("batched", **{"env.charge_ceiling": 0.004}), seed=2)
    learner.env.close()
    ctrl = controller_from_learner(learner)
    assert ctrl.charge_ceiling == 0.004
    path = export_controller(ctrl, "numpy", tmp_path / "policy.npz", load_vehicle(), "immd_phev")
    policy = ExportedPolicy.load(path)
    assert policy.meta["env_options"]["charge_ceiling"] == 0.004 and policy.charge_ceiling == 0.004
    _check_same_policy(_reference(ctrl), policy)
    ctrl.charge_ceiling = None
    assert simulate(ctrl, "udds", 0.28).summary["soc_end"] != simulate(policy, "udds", 0.28).summary["soc_end"]
    with pytest.raises(ValueError, match="charge_ceiling must be"):  # a file's bad value is refused on load
        ExportedPolicy({**policy.meta, "env_options": {**policy.meta["env_options"], "charge_ceiling": -0.01}},
                       policy._forward, "numpy")


def test_a_supervising_ceiling_is_off_in_training_and_on_in_every_controller() -> None:
    """``env.charge_ceiling_in_training=false``: the training env has no ceiling, the learned controllers
    (validation, evaluation, exports) apply it."""
    learner = build_learner(tiny_cfg("batched", **{"env.charge_ceiling": 0.004,
                                                   "env.charge_ceiling_in_training": False}), seed=2)
    learner.env.close()
    assert learner.env.core.charge_ceiling is None
    assert learner.env_options.charge_ceiling == 0.004 and controller_from_learner(learner).charge_ceiling == 0.004


def test_an_export_keeps_the_calibrated_target(tmp_path) -> None:
    """A kept policy's target shift (trainer.validation_ref_shifts) travels in the metadata: the exported
    policy builds the same soc feature and drives the same; a per-vehicle shift cannot be exported."""
    learner = build_learner(tiny_cfg("batched", **{"env.observation": ALL_FEATURES}), seed=3)
    learner.env.close()
    ctrl = controller_from_learner(learner, soc_ref_shift=-0.008)
    path = export_controller(ctrl, "numpy", tmp_path / "policy.npz", load_vehicle(), "immd_phev")
    policy = ExportedPolicy.load(path)
    assert policy.meta["soc_ref_shift"] == -0.008 and policy.soc_ref_shift == -0.008
    _check_same_policy(_reference(ctrl), policy)
    with pytest.raises(ValueError, match="soc_ref_shift must be one number"):
        export_controller(controller_from_learner(learner, soc_ref_shift=np.array([0.0, -0.004])), "numpy",
                          tmp_path / "two.npz", load_vehicle(), "immd_phev")


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    """A tiny trained multi-agent run (3 episodes of 40 steps, validated before and after)."""
    run = tmp_path_factory.mktemp("export") / "run"
    torch.set_num_threads(1)
    Trainer(tiny_cfg(**{"logger.backend": "none", "env.observation": ["t_dem", "soc", "speed", "accel"]}),
            run).train()
    return run


def test_cli_export_of_a_run_equals_its_policy(trained_run, tmp_path, capsys) -> None:
    for policy, formats in (("best", _formats()), ("last", ["numpy"])):
        reference = _reference(load_controller(trained_run, policy=policy))
        for fmt in formats:
            out = tmp_path / f"{policy}{SUFFIX[fmt]}"
            assert export_main([f"run_dir={trained_run}", f"format={fmt}", f"out={out}", f"policy={policy}"]) == 0
            exported = ExportedPolicy.load(out)
            assert exported.meta["source"]["policy"] == policy
            _check_same_policy(reference, exported)
    assert "wrote" in capsys.readouterr().out
    # default out: <run_dir>/export/policy_best.npz
    assert export_main([f"run_dir={trained_run}"]) == 0
    assert (trained_run / "export" / "policy_best.npz").is_file()


def test_numpy_export_is_plain_arrays_and_runs_without_torch(trained_run, tmp_path) -> None:
    out = tmp_path / "policy.npz"
    assert export_main([f"run_dir={trained_run}", "format=numpy", f"out={out}"]) == 0
    with np.load(out, allow_pickle=False) as f:  # raises on any object array
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["phev_marl"]))
    assert meta["env_options"]["observation"] == ["t_dem", "soc", "speed", "accel"] and meta["system"] == "multi"
    assert all(arrays[k].dtype == np.float32 for k in arrays if k.startswith("net"))
    ref = simulate(load_controller(trained_run), "udds", 0.28).summary
    code = (
        "import json, sys\n"
        "from phev_marl.control import ExportedPolicy\n"
        "from phev_marl.sim import simulate\n"
        f"s = simulate(ExportedPolicy.load({str(out)!r}), 'udds', 0.28).summary\n"
        "print(json.dumps({'torch': 'torch' in sys.modules, 'fuel': s['fuel_total_corrected_l_per_100km'],"
        " 'soc_end': s['soc_end']}))\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["torch"] is False, "running an exported numpy policy imported torch"
    assert got["fuel"] == pytest.approx(ref["fuel_total_corrected_l_per_100km"], rel=1e-5)
    assert got["soc_end"] == pytest.approx(ref["soc_end"], rel=1e-6)


def test_export_errors_name_the_problem(trained_run, tmp_path, capsys) -> None:
    assert export_main(["format=numpy"]) == 2
    assert "run_dir is required" in capsys.readouterr().err
    assert export_main([f"run_dir={trained_run}", "format=tflite"]) == 2
    assert "format must be one of" in capsys.readouterr().err
    assert export_main([f"run_dir={trained_run}", "format=onnx", f"out={tmp_path / 'p.npz'}"]) == 2
    assert ".onnx file" in capsys.readouterr().err
    assert export_main([f"run_dir={trained_run}", "policy=median"]) == 2
    assert "policy must be one of" in capsys.readouterr().err
    assert export_main([f"run_dir={tmp_path / 'nope'}"]) == 2
    assert "does not exist" in capsys.readouterr().err
    unfinished = tmp_path / "unfinished"
    shutil.copytree(trained_run, unfinished)
    metrics = json.loads((unfinished / "metrics.json").read_text())
    (unfinished / "metrics.json").write_text(json.dumps({**metrics, "episodes": 2}))  # of trainer.episodes=3
    assert export_main([f"run_dir={unfinished}", f"out={tmp_path / 'u.npz'}"]) == 2
    assert "allow_unfinished=true" in capsys.readouterr().err
    assert export_main([f"run_dir={unfinished}", f"out={tmp_path / 'u.npz'}", "allow_unfinished=true"]) == 0
    with pytest.raises(ValueError, match="does not exist"):
        ExportedPolicy.load(tmp_path / "missing.npz")
    (tmp_path / "p.tflite").write_text("x")
    with pytest.raises(ValueError, match="suffix"):
        ExportedPolicy.load(tmp_path / "p.tflite")


def test_exported_policy_refuses_a_vehicle_with_another_observation_scaling(trained_run, tmp_path) -> None:
    out = tmp_path / "policy.npz"
    assert export_main([f"run_dir={trained_run}", f"out={out}"]) == 0
    with np.load(out, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["phev_marl"]))
    meta["t_ref_nm"] *= 1.5  # as if trained on a stronger vehicle
    arrays["phev_marl"] = np.array(json.dumps(meta))
    arrays[SHA_KEY] = np.array(arrays_sha256(arrays))  # a consistent file: its content hash matches
    bad = tmp_path / "other_vehicle.npz"
    with open(bad, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(ValueError, match="t_ref_nm"):
        simulate(ExportedPolicy.load(bad), "udds", 0.28)
    meta["format_version"] = 99
    arrays["phev_marl"] = np.array(json.dumps(meta))
    arrays[SHA_KEY] = np.array(arrays_sha256(arrays))
    with open(bad, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(ValueError, match="format_version"):
        ExportedPolicy.load(bad)


def test_the_numpy_recipe_in_docs_deployment_gives_the_policys_actions(trained_run, tmp_path) -> None:
    """docs/deployment.md's by-hand numpy code (no phev_marl) computes what ExportedPolicy.act does."""
    out = tmp_path / "policy.npz"
    assert export_main([f"run_dir={trained_run}", f"out={out}"]) == 0
    text = (REPO / "docs" / "deployment.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    code = next(b for b in blocks if "def actor(" in b)
    ns: dict = {}
    exec(code.replace('"policy.npz"', repr(str(out))), ns)  # noqa: S102 - the doc's own snippet
    policy = ExportedPolicy.load(out)
    assert np.abs(ns["action"] - policy.act(ns["x"])).max() <= ACTION_TOL
    x = np.random.default_rng(0).uniform(-1, 1, (50, policy.n_features)).astype(np.float32)
    ns["x"] = x
    z = np.concatenate([ns["actor"](0, x), ns["actor"](1, x)], axis=1)
    by_hand = np.clip(ns["low"] + (ns["high"] - ns["low"]) * (np.tanh(z) + 1) / 2, -1, 1)
    assert np.abs(by_hand - policy.act(x)).max() <= ACTION_TOL


def test_phev_marl_cli_lists_export() -> None:
    from phev_marl.cli import COMMANDS

    assert COMMANDS["export"][:2] == ("phev_marl.train.export", "export_main")


def test_cli_export_says_what_it_is_doing(trained_run, tmp_path, capsys) -> None:
    out = tmp_path / "staged.npz"
    assert export_main([f"run_dir={trained_run}", f"out={out}"]) == 0
    captured = capsys.readouterr()
    stages = [line for line in captured.err.splitlines() if line.startswith("phev-marl export: ")]
    assert [s.split(": ", 1)[1].split(" ", 1)[0] for s in stages] == ["loading", "building", "writing"], stages
    assert str(trained_run) in stages[0] and str(out) in stages[2]
    assert captured.out.startswith(f"wrote {out}")


# numba, gymnasium, pettingzoo, torch and scipy refused: an exported numpy policy loads and acts anyway
_NUMPY_ONLY = """
import importlib.abc, json, sys
BLOCKED = {"numba", "gymnasium", "pettingzoo", "torch", "torchrl", "tensordict", "scipy"}
attempts = []

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            attempts.append(name)
            raise ImportError(f"{name} is blocked: a numpy-only deployment")
        return None

sys.meta_path.insert(0, Block())
import numpy as np
from phev_marl.control import ExportedPolicy
from phev_marl.envs import EnvOptions
policy = ExportedPolicy.load(sys.argv[1])
obs = np.asarray(json.loads(sys.argv[2]), np.float32)
print(json.dumps({"actions": policy.act(obs).tolist(), "attempts": attempts,
                  "default_env": policy.options == EnvOptions()}))
"""


def test_an_exported_numpy_policy_loads_and_acts_with_numpy_alone(trained_run, tmp_path) -> None:
    out = tmp_path / "policy.npz"
    assert export_main([f"run_dir={trained_run}", "format=numpy", f"out={out}"]) == 0
    policy = ExportedPolicy.load(out)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, policy.n_features)).astype(np.float32)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", _NUMPY_ONLY, str(out), json.dumps(obs.tolist())],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["attempts"] == [], f"the numpy-only path tried to import {got['attempts']}"
    np.testing.assert_array_equal(np.asarray(got["actions"]), policy.act(obs))
    assert got["default_env"] is False  # this run observes more than the default env (the fixture's options)
