"""Nothing lost, nothing half-done: config checks before any work, resume that cannot
destroy a run and continues bit for bit, Ctrl-C and SIGTERM, safe checkpoints, cycle files, actions,
``--help``. Each test reproduces a failure of the issue and failed before the fix.

Trainings are tiny (episodes of 20 steps, validation and evaluation on one case).
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from phev_marl import cycles
from phev_marl._cli_args import COMMAND_ARGS
from phev_marl.cli import main as cli_main
from phev_marl.envs import multimode_phev_v0
from phev_marl.train.cli import train_main
from phev_marl.train.config import ConfigError, default_config, validate
from phev_marl.train.policy import CheckpointError, checkpoint_path, read_checkpoint
from phev_marl.train.trainer import NonFiniteError, Trainer, TrainerError
from tiny_runs import SMOKE

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def micro_cfg(system: str = "multi", backend: str = "batched", **over):
    """Episodes of 20 steps, 10 steps a batch, validation on one case, evaluation on UDDS."""
    cfg = default_config()
    cfg.agent.system = system
    cfg.env.backend = backend
    cfg.env.num_envs = 2 if backend == "batched" else 1
    cfg.trainer.episodes = 4
    cfg.trainer.max_episode_steps = 20
    cfg.trainer.frames_per_batch = 10 * cfg.env.num_envs
    cfg.trainer.updates_per_batch = 2
    cfg.trainer.learning_starts = 20
    cfg.trainer.eval_every = 0
    cfg.trainer.eval_cycles = ["udds"]
    cfg.trainer.validation_cycles = ["learning_fixed"]
    cfg.trainer.validation_socs = [0.28]
    cfg.trainer.progress = False
    cfg.trainer.compare_baselines = False
    cfg.trainer.save_replay_buffer = True
    cfg.logger.backend = "none"
    cfg.agent.actor_cells = cfg.agent.critic_cells = 16
    cfg.agent.buffer_size = 2000
    cfg.agent.batch_size = 16
    for key, value in over.items():
        OmegaConf.update(cfg, key, value, merge=False)
    validate(cfg)
    return cfg


# -- 1. one validation pass before any work --------------------------------------------------------


@pytest.mark.parametrize("key,value,match", [
    ("env.initial_soc", 0.9, r"env.initial_soc: initial_soc=0.9 lies outside the SoC window"),
    ("env.soc_ref", 0.9, r"env.soc_ref: soc_ref=0.9 lies outside the SoC window"),
    ("env.soc_shaping", 1.5, r"env.soc_shaping: soc_shaping must be <="),
    ("env.observation", ["bogus"], r"env.observation: unknown observation feature 'bogus'"),
    ("trainer.eval_initial_soc", 0.9, r"trainer.eval_initial_soc=0.9 lies outside the SoC window"),
    ("trainer.validation_socs", [0.3, 0.95], r"trainer.validation_socs\[1\]=0.95 lies outside"),
    ("agent.actor_lr", 1e10, r"agent.actor_lr must be <= 1.0, got 10000000000.0"),
    ("agent.critic_lr", 2.0, r"agent.critic_lr must be <= 1.0, got 2.0"),
    ("env.relevance_ratio", 1.5, r"env.relevance_ratio: relevance_ratio must be <= 1"),
    ("env.initial_soc_range", [0.1, 0.3], r"env.initial_soc_range: initial_soc=\[0.1\] lies outside"),
])
def test_validate_rejects_what_the_env_would_reject(key, value, match) -> None:
    cfg = default_config()
    OmegaConf.update(cfg, key, value, merge=False)
    with pytest.raises(ConfigError, match=match):
        validate(cfg)


def test_keys_the_system_does_not_read_are_rejected() -> None:
    cfg = default_config()
    cfg.agent.system = "single"
    with pytest.raises(ConfigError, match=r"env.relevance_ratio applies only to agent.system=multi"):
        validate(cfg, overrides=["agent.system=single", "env.relevance_ratio=0.4"])
    validate(cfg, overrides=["agent.system=single"])
    cfg = default_config()
    with pytest.raises(ConfigError, match=r"agent.td3.policy_delay applies only to agent.algorithm=td3"):
        validate(cfg, overrides=["agent.td3.policy_delay=3"])


def test_rejected_run_and_sweep_leave_no_run_dir(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    assert train_main([*SMOKE, "env.initial_soc=0.9", f"hydra.run.dir={run}"]) == 2
    assert not run.exists()
    sweep = tmp_path / "sweep"
    code = train_main(["-m", *SMOKE, "env.initial_soc=0.9,0.95", f"hydra.sweep.dir={sweep}"])
    assert code == 2
    err = capsys.readouterr().err
    assert "sweep job 0 rejected" in err and "sweep job 1 rejected" in err and "Traceback" not in err
    assert not (sweep / "0").exists() and not (sweep / "1").exists()
    rejected = json.loads((sweep / "rejected.json").read_text())
    assert [r["job"] for r in rejected] == [0, 1]
    assert "env.initial_soc" in rejected[0]["error"]


# -- 2./3. resume: cannot destroy, continues exactly ----------------------------------------------------


def _files(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def test_failed_resume_leaves_the_run_untouched(tmp_path) -> None:
    run = tmp_path / "run"
    assert train_main([*SMOKE, "trainer.episodes=1", f"hydra.run.dir={run}"]) == 0
    before = _files(run)
    assert "config.yaml" in before and ".hydra/config.yaml" in before
    for bad in (["agent.actor_depth=2"], ["trainer.episodes=0"], ["env.relevance_ratio=0.5"]):
        code = train_main([*SMOKE, "trainer.episodes=1", *bad, "trainer.resume=true",
                           f"hydra.run.dir={run}"])
        assert code == 2, bad
        assert _files(run) == before, f"{bad} changed the run dir"
    run2 = tmp_path / "run2"
    assert train_main([*SMOKE, "trainer.episodes=8", f"hydra.run.dir={run2}"]) == 0
    before = _files(run2)
    assert train_main([*SMOKE, "trainer.episodes=3", "trainer.resume=true",
                       f"hydra.run.dir={run2}"]) == 2, "fewer episodes than already trained"
    assert _files(run2) == before
    assert cli_main(["evaluate", f"run_dir={run2}", "cycle=udds"]) == 0


def _state(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in trainer.learner.loss.state_dict().items() if isinstance(v, torch.Tensor)}


@pytest.mark.parametrize(("backend", "system"), [
    # The fast tier's case (the batched backend's is tests/test_resume.py's split at any episode); the
    # others in the slow tier.
    ("pettingzoo", "joint"),
    *(pytest.param(b, s, marks=pytest.mark.slow) for b, s in
      [("batched", "multi"), ("batched", "single"), ("batched", "joint"), ("pettingzoo", "multi"),
       ("pettingzoo", "single")]),
])
def test_resume_equals_an_uninterrupted_run_bit_for_bit(tmp_path, system, backend) -> None:
    n = 2 if backend == "batched" else 1
    whole = Trainer(micro_cfg(system, backend, **{"trainer.episodes": 4 * n}), tmp_path / "whole")
    res_whole = whole.train()
    first = Trainer(micro_cfg(system, backend, **{"trainer.episodes": 2 * n}), tmp_path / "split")
    first.train()
    assert read_checkpoint(checkpoint_path(tmp_path / "split"))["exact_resume"] is True
    second = Trainer(micro_cfg(system, backend, **{"trainer.episodes": 4 * n, "trainer.resume": True}),
                     tmp_path / "split")
    res_split = second.train()
    a = [h.to_dict() for h in res_whole.history]
    b = [h.to_dict() for h in res_split.history]
    for rows in (a, b):
        for r in rows:
            for k in ("frames_per_s", "wall_time_s"):
                r.pop(k)
    assert a == b
    assert res_whole.eval_last == res_split.eval_last
    sa, sb = _state(whole), _state(second)
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_resume_keeps_the_averaged_policy(tmp_path) -> None:
    """agent.policy_ema_tau > 0: the checkpoint holds the averaged actor, so a resumed run validates and
    keeps the same averaged policies as an uninterrupted one."""
    over = {"agent.policy_ema_tau": 0.1}
    whole = Trainer(micro_cfg(**over, **{"trainer.episodes": 8}), tmp_path / "whole")
    whole.train()
    Trainer(micro_cfg(**over, **{"trainer.episodes": 4}), tmp_path / "split").train()
    second = Trainer(micro_cfg(**over, **{"trainer.episodes": 8, "trainer.resume": True}), tmp_path / "split")
    second.train()
    a, b = whole.learner.policy_state(), second.learner.policy_state()
    assert a is not None and b is not None and a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert whole.best["episode"] == second.best["episode"]
    assert all(torch.equal(whole.best["actor"][k], second.best["actor"][k]) for k in a)


# -- 4. Ctrl-C and SIGTERM ------------------------------------------------------------------------


def _start_training(run: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "phev_marl.cli", "train", *SMOKE, "trainer.learning_starts=100",
                             "agent.batch_size=64", "trainer.episodes=100000", f"hydra.run.dir={run}"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_episodes(run: Path, proc: subprocess.Popen, timeout_s: float = 240.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, proc.communicate()
        try:
            if json.loads((run / "metrics.json").read_text()).get("episodes", 0) >= 4:
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("training did not start")


@pytest.mark.parametrize("signum,code", [
    (signal.SIGINT, 130),
    # SIGTERM's exit code and one line in the fast tier: tests/test_signals.py (start-up, a second signal)
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)])
def test_signal_writes_checkpoint_and_exits(tmp_path, signum, code) -> None:
    run = tmp_path / "run"
    proc = _start_training(run)
    _wait_for_episodes(run, proc)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "trainer.resume=true" in err
    assert not (run / ".lock").exists(), "the run dir's lock goes with the interrupted training"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    state = read_checkpoint(checkpoint_path(run))
    assert state["episode"] == metrics["episodes"] >= 4
    if signum == signal.SIGINT:  # and the run goes on from there
        more = state["episode"] + 4
        assert train_main([*SMOKE, "trainer.learning_starts=100", "agent.batch_size=64", f"trainer.episodes={more}",
                           "trainer.resume=true", f"hydra.run.dir={run}"]) == 0
        assert json.loads((run / "metrics.json").read_text())["status"] == "done"


# -- non-finite guards ------------------------------------------------------------------------------


@pytest.mark.parametrize("what", ["loss", "parameter"])
def test_non_finite_stops_and_keeps_the_last_checkpoint(tmp_path, monkeypatch, what) -> None:
    run = tmp_path / "run"
    Trainer(micro_cfg(**{"trainer.episodes": 2}), run).train()
    good = checkpoint_path(run).read_bytes()
    from phev_marl.train.learners import Learner

    original = Learner.update
    calls = [0]

    def broken(self, batch):
        out = original(self, batch)
        calls[0] += 1
        if what == "loss":
            return float("nan"), out[1]
        if calls[0] % 2 == 0:  # the last update of a round (updates_per_batch=2): its losses are still finite
            with torch.no_grad():
                next(self.loss.parameters()).fill_(float("inf"))
        return out

    monkeypatch.setattr(Learner, "update", broken)
    trainer = Trainer(micro_cfg(**{"trainer.episodes": 6, "trainer.resume": True}), run)
    with pytest.raises(NonFiniteError, match=rf"non-finite {what}.* at episode 3"):
        trainer.train()
    assert checkpoint_path(run).read_bytes() == good
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "non-finite" in metrics["error"]


# -- 5. checkpoints that name themselves and load safely ------------------------------------------------


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {_Evil.marker}",))


def test_checkpoint_errors_name_the_file_and_never_run_code(tmp_path) -> None:
    run = tmp_path / "run"
    Trainer(micro_cfg(**{"trainer.episodes": 2}), run).train()
    ckpt = checkpoint_path(run)
    state = read_checkpoint(ckpt, system="multi")
    assert state["format"] == "phev-marl/checkpoint" and state["version"] == 2 and state["system"] == "multi"
    with pytest.raises(CheckpointError, match=r"holds an agent.system=multi run, not single"):
        read_checkpoint(ckpt, system="single")
    raw = ckpt.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match=r"truncated.pt.* unreadable or truncated"):
        read_checkpoint(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"learner": {}, "episode": 1}, foreign)
    with pytest.raises(CheckpointError, match=r"foreign.pt.* was not written by phev-marl"):
        read_checkpoint(foreign)
    old = tmp_path / "old.pt"
    torch.save({"format": "phev-marl/checkpoint", "version": 1}, old)
    with pytest.raises(CheckpointError, match=r"old.pt.* format version 1"):
        read_checkpoint(old)
    _Evil.marker = str(tmp_path / "pwned")
    evil = tmp_path / "evil.pt"
    with open(evil, "wb") as fh:
        pickle.dump({"format": "phev-marl/checkpoint", "version": 2, "x": _Evil()}, fh)
    ckpt.write_bytes(evil.read_bytes())
    with pytest.raises(CheckpointError, match=r"last.pt.* holds objects other than tensors"):
        read_checkpoint(ckpt)
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=udds"]) == 2
    assert not Path(_Evil.marker).exists(), "loading the checkpoint ran code"
    with pytest.raises(TrainerError, match=r"cannot resume: checkpoint .*last.pt"):
        Trainer(micro_cfg(**{"trainer.episodes": 4, "trainer.resume": True}), run)


def test_package_never_unpickles_arbitrary_objects() -> None:
    offenders = [str(p.relative_to(REPO)) for p in (REPO / "phev_marl").rglob("*.py")
                 if "weights_only=False" in p.read_text() or "allow_pickle=True" in p.read_text()]
    assert offenders == []


# -- 7. cycle files and actions ------------------------------------------------------------------------


@pytest.mark.parametrize("text,match", [
    ("time_s,speed_kmh\n0,0\n1,3,2\n", r"line 3: the row has 3 fields but the header has 2"),
    ("time_s,speed_kmh\n0,0\n1,100\n2,500\n", r"line 4: speed_kmh = 500 is 500.0 km/h, above the limit of 250"),
    ("time_s,speed_kmh\n0,0\n1,200\n", r"changes by \+55.56 m/s\^2 .* beyond the limit of 6 m/s\^2"),
    ("time_s,speed_kmh\n0,0\n1,0\n2,0\n", r"the cycle covers no distance"),
])
def test_implausible_cycle_files_are_errors(tmp_path, text, match) -> None:
    path = tmp_path / "c.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        cycles.load(path)


def test_cycle_limits_can_be_raised_explicitly(tmp_path) -> None:
    path = tmp_path / "fast.csv"
    path.write_text("time_s,speed_kmh\n0,0\n1,20\n2,40\n3,280\n")
    with pytest.raises(ValueError, match="above the limit"):
        cycles.load(path)
    assert cycles.load(path, max_speed_kmh=300, max_accel_mps2=80).max_speed_kmh == pytest.approx(280)


@pytest.mark.parametrize("bad", [["0.5"], [True], np.array([1 + 1j]), np.array([0.5], dtype=object)])
def test_actions_of_non_real_dtype_name_agent_and_dtype(bad) -> None:
    env = multimode_phev_v0.parallel_env(cycle="udds")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action for agent 'mg1' must be a numeric array \(real dtype\).*dtype"):
        env.step({"mg1": bad, "mg2": np.zeros(1, np.float32)})


def test_rejected_step_changes_no_counter_and_no_state() -> None:
    env = multimode_phev_v0.parallel_env(cycle="udds")
    env.reset(seed=0)
    soc = env.core.soc.copy()
    with pytest.raises(ValueError, match=r"action for agent 'mg2' is nan"):
        env.step({"mg1": np.array([5.0], np.float32), "mg2": np.array([np.nan], np.float32)})
    assert env.core.n_clipped.tolist() == [0] and env.core.k.tolist() == [0]
    assert np.array_equal(env.core.soc, soc)
    _, _, _, _, info = env.step({"mg1": np.array([5.0], np.float32), "mg2": np.zeros(1, np.float32)})
    assert info["mg1"]["action_clipped"] == 1.0


def test_aec_step_after_the_end_raises() -> None:
    aec = multimode_phev_v0.env(cycle=cycles.load("udds").segment(0, 3))
    aec.reset(seed=0)
    for _ in aec.agent_iter(20):
        _, _, term, trunc, _ = aec.last()
        aec.step(None if (term or trunc) else np.zeros(1, np.float32))
    with pytest.raises(ValueError, match=r"step\(\) called after the episode ended"):
        aec.step(np.zeros(1, np.float32))


# -- 9. --help -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", sorted(COMMAND_ARGS))
def test_help_lists_every_key(command, capsys) -> None:
    assert cli_main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: phev-marl {command}")
    for key, arg in COMMAND_ARGS[command].items():
        assert f"  {key} " in out and arg.type in out


def test_parsers_accept_exactly_the_documented_keys(capsys) -> None:
    for command in COMMAND_ARGS:
        assert cli_main([command, "no_such_key=1"]) == 2, command
        assert "no_such_key" in capsys.readouterr().err
