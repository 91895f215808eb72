"""The in-environment recipes of examples/, run for a few hundred steps (docs/integrations.md says
what runs where). Each recipe runs once as documented, ``python examples/<name>.py ...`` in a fresh
process (nothing imported or registered for it by this process); its ``run()`` returns what its
script prints, and the in-process tests check the things the recipes exist for: truncations stay
truncations, the last step's info survives, seeding works, and a policy drives a cycle."""

from __future__ import annotations

import importlib.util
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

from phev_marl import cycles

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
SHORT = cycles.load("udds").segment(0, 100)  # episodes of 100 steps: a few cycle ends in 300 steps


def _small() -> dict:
    """Small nets and batches (a fresh dict: SB3 writes into policy_kwargs)."""
    return {"batch_size": 32, "policy_kwargs": {"net_arch": [32, 32]}}


@pytest.fixture(autouse=True)
def _one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # the recipes' nets are tiny; more threads only contend on a loaded machine
    yield
    torch.set_num_threads(n)


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


# -- each recipe as documented, in a process of its own ----------------------------------------------

RECIPES = [  # (script, its arguments after the short cycle, the library, the start of its first line of output)
    ("sb3_gym.py", ["--algo", "sac"], "stable_baselines3", "sac on phev_marl/MultiModePHEV-Joint-v0: 300 steps"),
    ("sb3_supersuit.py", ["--vehicles", "1"], "supersuit", "SAC, one policy for both agents: 300 slot-steps, 2 slots"),
    ("skrl_ppo.py", [], "skrl", "ippo: 300 steps"),
    ("tianshou_sac.py", ["--hidden", "16", "--batch-size", "16"], "rliable",
     "tianshou SAC on phev_marl/MultiModePHEV-Joint-v0: 300 steps"),
]
SLOW_RECIPES = {"sb3_supersuit.py", "skrl_ppo.py"}
"""Run as documented only in the slow tier: the fast tier runs their ``run()`` in this process (below), and
a fresh process's plain ids through the other two recipes and tests/test_registration.py."""


@pytest.mark.parametrize(("script", "args", "library", "expect"),
                         [pytest.param(*r, marks=[pytest.mark.slow] if r[0] in SLOW_RECIPES else [],
                                       id=r[0].removesuffix(".py")) for r in RECIPES])
def test_recipe_runs_as_documented_in_a_fresh_process(tmp_path, script, args, library, expect) -> None:
    """``PYTHONPATH=. python examples/<script> --steps 300 --cycle <100 s of UDDS> ...``: the plain
    Gymnasium ids resolve from the recipe's own ``import phev_marl``."""
    pytest.importorskip(library)
    csv = tmp_path / "udds_100s.csv"
    np.savetxt(csv, np.column_stack([SHORT.time_s, SHORT.speed_mps]), delimiter=",", header="time_s,speed_mps",
               comments="")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(PYTHONPATH=str(EXAMPLES.parent), OMP_NUM_THREADS="1")  # the nets are tiny: one thread
    proc = subprocess.run([sys.executable, f"examples/{script}", "--steps", "300", "--cycle", str(csv),
                           "--score-cycles", str(csv), *args],
                          capture_output=True, text=True, env=env, timeout=600, cwd=EXAMPLES.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith(expect), proc.stdout
    _check_table(proc.stdout, "udds_100s")
    if script == "tianshou_sac.py":
        # Tianshou's high-level API watches the policy with render_mode="human" by default: without a
        # display the env says so once (logged) and the watch episode runs. Its start_timesteps (100) and
        # the 300 steps are 4 cycles of 100 steps in the buffer, every end a truncation.
        assert "buffer: 4 truncated, 0 terminated; watched 1 episodes" in proc.stdout, proc.stdout
        assert "render_mode='human' found no display" in proc.stderr, proc.stderr[-3000:]


def _check_table(text: str, cycle: str) -> None:
    """The recipe printed the comparison table: its title, the cycle's section, the header with the
    same-SoC gap to DP, and one row for each of rule-based, adaptive ECMS, DP and the trained policy."""
    lines = text.splitlines()
    assert "# Comparison (paper Table 8 with the DP optimum)" in lines, text
    assert f"## {cycle}" in lines, text
    header = next(line for line in lines if line.startswith("| Initial SoC | Method |"))
    assert "| Same-SoC gap to DP (%) |" in header and "| Corrected fuel (L/100 km) |" in header
    rows = [line for line in lines if line.startswith("| 0.28 |")]
    assert [r.split("|")[2].strip() for r in rows[:3]] == ["Rule-based", "Adaptive ECMS", "DP optimum"], rows
    assert len(rows) == 4, rows
    gap = header.split("|").index(" Same-SoC gap to DP (%) ")
    assert all(r.split("|")[gap].strip() not in ("", "–") for r in rows), rows  # a number in every row


# -- what the recipes exist for, in this process --------------------------------------------------


@pytest.mark.parametrize(("algo", "env"), [("sac", "joint"), ("td3", "single")])
def test_sb3_on_the_gym_envs_bootstraps_at_cycle_ends(algo, env) -> None:
    pytest.importorskip("stable_baselines3")
    r = _example("sb3_gym").run(algo, env, steps=300, cycle=SHORT, eval_cycle=SHORT, learning_starts=100,
                                gradient_steps=1, train_freq=4, score_cycles=[SHORT], **_small())
    _check_table(r["table"], SHORT.name)
    assert [row["method"] for row in r["rows"]] == ["rule", "aecms", "dp", f"sb3_{algo}"]
    assert r["ended"] == 3 and r["truncated"] == 3  # every cycle end is a timeout in the replay buffer
    assert np.isfinite(r["fuel_g"]) and 0.15 <= r["soc_end"] <= 0.85


def test_sb3_through_supersuit_keeps_truncation_last_info_and_seed() -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from phev_marl.envs import multimode_phev_v0

    r = _example("sb3_supersuit").run(steps=300, vehicles=1, cycle=SHORT, seed=3, learning_starts=100,
                                      gradient_steps=1, train_freq=4, score_cycles=[SHORT], **_small())
    _check_table(r["table"], SHORT.name)
    # 300 slot-steps = 150 steps of each agent of one vehicle (SB3 rounds up to train_freq): one cycle end per slot.
    assert r["slots"] == 2 and 150 <= r["slot_steps"] < 200
    assert r["ends_timeout"] == 2 and r["ends_terminal"] == 0  # both agents' cycle end bootstraps
    assert len(r["ends"]) == 2 and all(e["TimeLimit.truncated"] for e in r["ends"])
    assert all("terminal_observation" in e and "reset_info" in e for e in r["ends"])
    # The last step's info is the step's, not the reset's: its wheel demand is the cycle's last step's
    # (whatever the actions), where the reset info has 0.
    env = multimode_phev_v0.parallel_env(cycle=SHORT)
    env.reset(seed=3)
    for _ in range(SHORT.n_steps):
        *_, infos = env.step({"mg1": np.zeros(1, np.float32), "mg2": np.ones(1, np.float32)})
    assert infos["mg1"]["t_dem_nm"] != 0.0
    for e in r["ends"]:
        assert e["t_dem_nm"] == infos["mg1"]["t_dem_nm"] and e["reset_info"]["t_dem_nm"] == 0.0
        assert e["fuel_total_g"] >= e["fuel_g"] >= 0.0


def test_sb3_vec_env_seed_reproduces_episodes() -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from phev_marl.envs.sb3 import sb3_vec_env

    kw = dict(cycle="learning", initial_soc=(0.25, 0.35), soc_ref=0.3, observation=["soc", "agent_id"])
    first = []
    for _ in range(2):
        venv = sb3_vec_env(2, **kw)
        assert venv.seed(7) == [7, 7, 8, 8]  # the seed of each slot's vehicle
        first.append(venv.reset())
    np.testing.assert_array_equal(first[0], first[1])
    assert first[0][:, 1].tolist() == [-1.0, 1.0, -1.0, 1.0]  # vehicle-major slots: mg1, mg2, mg1, mg2
    assert first[0][0, 0] != first[0][2, 0]  # vehicles 0 and 1 start from different SoCs (seeds 7, 8)


@pytest.mark.parametrize("algo", ["ippo", "mappo"])
def test_skrl_ppo_bootstraps_truncation_and_trains(algo) -> None:
    pytest.importorskip("skrl")
    r = _example("skrl_ppo").run(algo, steps=300, cycle=SHORT, rollouts=64, hidden=16, score_cycles=[SHORT])
    _check_table(r["table"], SHORT.name)
    assert r["time_limit_bootstrap"] == {"mg1": True, "mg2": True}  # skrl's default is False
    assert r["cycle_ends"] == 3 and r["updated"]
    assert np.isfinite(r["fuel_g"]) and 0.15 <= r["soc_end"] <= 0.85


@pytest.mark.slow
@pytest.mark.parametrize(("script", "args", "expect"), [
    ("benchmarl.sh", ["2000"], ["benchmarl iddpg: ", "benchmarl maddpg: "]),
    ("rllib.sh", ["1"], ["rllib ppo: 1 iterations"]),
])
def test_isolated_recipe_in_its_own_venv(tmp_path, script, args, expect) -> None:
    """Builds the recipe's venv (CPU torch, the library, phev-marl --no-deps) and runs it; minutes, and
    it needs the package indexes (VENV=... in the environment reuses a venv)."""
    import os
    import subprocess

    env = dict(os.environ)
    env.setdefault("VENV", str(tmp_path / "venv"))
    proc = subprocess.run(["bash", str(EXAMPLES / "isolated" / script), *args], capture_output=True, text=True,
                          env=env, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    for line in expect:
        assert line in proc.stdout, proc.stdout[-2000:]
