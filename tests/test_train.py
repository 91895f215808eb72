"""The TorchRL DDPG learners, the training loop, logging, checkpoints, resume and the CLI.

Every training here is tiny (episodes of a few dozen steps, evaluation on UDDS only) so the file runs
in well under a minute or two on a busy 2-core machine. The learning-quality run is a benchmark
(benchmarks/bench_train.py), not a test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from phev_marl.envs.options import EnvOptions
from phev_marl.sim import simulate
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.config import default_config, validate
from phev_marl.train.learners import build_learner
from phev_marl.train.policy import SUMMARY_KEYS, controller_from_learner, load_controller, summary_of
from phev_marl.train.trainer import Trainer, TrainerError, convergence_episode
from phev_marl.cli import main as cli_main
from tiny_runs import ONE_CASE, ONE_VALIDATION_CASE

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def tiny_cfg(backend: str = "pettingzoo", **over):
    """A config of a few hundred frames: 3 episodes of 40 steps, validation on one case, eval on UDDS, no figures.

    ``backend="pettingzoo"`` (one vehicle through TorchRL's wrappers) or ``"batched"`` (4 vehicles).
    """
    cfg = default_config()
    cfg.env.backend = backend
    cfg.env.num_envs = 1 if backend == "pettingzoo" else 4
    cfg.trainer.episodes = 3
    cfg.trainer.max_episode_steps = 40
    cfg.trainer.frames_per_batch = 20
    cfg.trainer.learning_starts = 40
    cfg.trainer.updates_per_frame = 0.25
    cfg.trainer.eval_every = 0
    cfg.trainer.eval_cycles = ["udds"]
    for key, value in ONE_VALIDATION_CASE.items():
        OmegaConf.update(cfg, key, value, merge=False)
    cfg.trainer.progress = False
    cfg.trainer.compare_baselines = False
    cfg.logger.figures = False
    cfg.agent.actor_cells = cfg.agent.critic_cells = 16
    cfg.agent.buffer_size = 1000
    cfg.agent.batch_size = 64
    cfg.trainer.updates_per_batch = None
    cfg.trainer.num_threads = 1  # tiny networks; the default's auto is tested in test_auto_threads_*
    for key, value in over.items():
        OmegaConf.update(cfg, key, value, merge=False)
    validate(cfg)
    return cfg


def _scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}, acc.Tags()


# -- learners --------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["pettingzoo", "batched"])
@pytest.mark.parametrize("system,critic", [("multi", "independent"), ("multi", "centralised"),
                                           ("single", "independent"), ("joint", "independent")])
def test_tiny_training_trains_and_evaluates(tmp_path, system, critic, backend) -> None:
    cfg = tiny_cfg(backend, **{"agent.system": system, "agent.critic": critic, "logger.backend": "none"})
    result = Trainer(cfg, tmp_path / "run").train()
    # The batched backend's 4 vehicles end their 40-step episodes together: 160 frames for 3 episodes.
    assert result.episodes == 3 and result.frames == (120 if backend == "pettingzoo" else 160)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["updates"] > 0
    assert set(metrics["eval"]) == {"udds"} and set(metrics["eval"]["udds"]) == set(SUMMARY_KEYS)
    assert metrics["computation_time_s"] > 0
    assert "convergence_episode" in metrics and [h["episode"] for h in metrics["history"]] == [1, 2, 3]
    assert all(np.isfinite(h["reward_total"]) and h["steps"] == 40 for h in metrics["history"])
    agents = {"multi": ["mg1", "mg2"], "single": ["mg1"], "joint": ["joint"]}[system]
    assert list(metrics["history"][0]["reward"]) == agents
    # The saved policy drives the simulator deterministically.
    ctrl = load_controller(tmp_path / "run")
    a = simulate(ctrl, "udds", 0.28).summary
    b = simulate(load_controller(tmp_path / "run"), "udds", 0.28).summary
    assert a == b
    assert a["fuel_corrected_l_per_100km"] == pytest.approx(metrics["eval"]["udds"]["fuel_corrected_l_per_100km"])


@pytest.mark.parametrize("system,critic", [("multi", "independent"), ("multi", "centralised"),
                                           ("single", "independent"), ("joint", "independent")])
def test_td3_builds_and_trains_on_every_system(tmp_path, system, critic) -> None:
    cfg = tiny_cfg("batched", **{"agent.system": system, "agent.critic": critic, "agent.algorithm": "td3",
                                 "logger.backend": "none", "trainer.episodes": 4})
    Trainer(cfg, tmp_path / "run").train()
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["updates"] > 0 and metrics["status"] == "done"
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=False)["learner"]
    q_params = [k for k in state["loss"] if k.startswith("qvalue_network_params")]
    assert q_params and all(state["loss"][k].shape[0] == 2 for k in q_params), "twin critics"
    assert state["n_updates"] == metrics["updates"]


def test_td3_delays_actor_updates() -> None:
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg("batched", **{"agent.algorithm": "td3", "agent.td3.policy_delay": 2}))
    with torch.no_grad():
        batch = learner.env.rollout(16, learner.exploration, break_when_any_done=False).reshape(-1)
    batch = batch.select(*learner.keys.replay)
    actor = [p.detach().clone() for p in learner.loss.actor_network_params.flatten_keys().values()]
    learner.update(batch)  # update 1: critics only
    after1 = [p.detach().clone() for p in learner.loss.actor_network_params.flatten_keys().values()]
    assert all(torch.equal(a, b) for a, b in zip(actor, after1))
    learner.update(batch)  # update 2: critics and actor
    after2 = list(learner.loss.actor_network_params.flatten_keys().values())
    assert any(not torch.equal(a, b) for a, b in zip(after1, after2))
    learner.env.close()


@pytest.mark.parametrize("system", ["multi", "single", "joint"])
def test_preact_penalty_pulls_a_saturated_actor_back(system) -> None:
    """An actor driven deep into tanh saturation gets almost no gradient from the critic; the pre-tanh
    hinge (agent.preact_penalty) moves it back towards |z| <= 3, through the parameters the actor's
    optimiser steps. Without the penalty the same updates leave it saturated."""
    from phev_marl.train.learners import PREACT_BOUND, preact_hinge

    def saturated_run(penalty: float) -> tuple[float, float]:
        torch.manual_seed(0)
        learner = build_learner(tiny_cfg("batched", **{"agent.system": system, "agent.preact_penalty": penalty,
                                                       "agent.actor_lr": 1e-2}))
        with torch.no_grad():
            batch = learner.env.rollout(16, learner.exploration, break_when_any_done=False).reshape(-1)
        batch = batch.select(*learner.keys.replay)
        params = learner.loss.actor_network_params.flatten_keys()
        last_bias = [k for k in params.keys() if "bias" in k][-1]
        with torch.no_grad():
            params[last_bias].fill_(-12.0)  # every action at its lower bound, tanh'(z) ~ 1e-10

        def hinge() -> float:
            with torch.no_grad(), learner.loss.actor_network_params.to_module(learner.loss.actor_network):
                return float(preact_hinge(learner.actor_net(batch[learner.keys.observation])))

        before = hinge()
        for _ in range(20):
            learner.update(batch)
        learner.env.close()
        return before, hinge()

    before, with_penalty = saturated_run(1.0)
    _, without = saturated_run(0.0)
    assert before > (12.0 - PREACT_BOUND - 2.0) ** 2  # saturated to begin with
    assert with_penalty < 0.5 * before
    assert without > 0.9 * before


def test_learning_rates_decay_linearly_over_the_configured_frames() -> None:
    """agent.lr_decay_frames=F, agent.lr_end_fraction=e: both Adam rates fall linearly from their configured
    values to e times them at F frames, then stay; F = 0 leaves them alone."""
    learner = build_learner(tiny_cfg("batched", **{"agent.lr_decay_frames": 100, "agent.lr_end_fraction": 0.1,
                                                   "agent.actor_lr": 2e-4, "agent.critic_lr": 1e-3}))

    def rates() -> tuple[float, float]:
        return learner.actor_optim.param_groups[0]["lr"], learner.critic_optim.param_groups[0]["lr"]

    for frames, factor in ((0, 1.0), (50, 0.55), (100, 0.1), (400, 0.1), (25, 0.775)):
        learner.anneal_lr(frames)
        assert rates() == pytest.approx((2e-4 * factor, 1e-3 * factor), rel=1e-12)
    learner.env.close()
    constant = build_learner(tiny_cfg("batched", **{"agent.actor_lr": 2e-4}))
    constant.anneal_lr(10_000)
    assert constant.actor_optim.param_groups[0]["lr"] == 2e-4
    constant.env.close()


def test_actor_warmup_trains_the_critics_first() -> None:
    """agent.actor_warmup_updates=k: the first k updates leave the actor alone and move the critic and
    its target; update k + 1 moves the actor."""
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg("batched", **{"agent.actor_warmup_updates": 2}))
    with torch.no_grad():
        batch = learner.env.rollout(16, learner.exploration, break_when_any_done=False).reshape(-1)
    batch = batch.select(*learner.keys.replay)

    def actor() -> list[torch.Tensor]:
        return [p.detach().clone() for p in learner.loss.actor_network_params.flatten_keys().values()]

    start, target = actor(), learner.loss.target_value_network_params.clone()
    learner.update(batch)
    learner.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(start, actor()))
    moved = learner.loss.target_value_network_params
    assert any(not torch.equal(target.flatten_keys()[k], moved.flatten_keys()[k]) for k in target.flatten_keys().keys())
    learner.update(batch)
    assert any(not torch.equal(a, b) for a, b in zip(start, actor()))
    learner.env.close()


def test_policy_ema_averages_the_actor_steps_and_is_what_validation_keeps(tmp_path) -> None:
    """agent.policy_ema_tau=t: after each actor step the averaged weights move t of the way to the
    actor's (w_avg <- w_avg + t (w - w_avg), from the initial actor); tau 0 keeps none. The trainer
    validates and keeps that average, not the online actor."""
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg("batched", **{"agent.policy_ema_tau": 0.25}))
    with torch.no_grad():
        batch = learner.env.rollout(16, learner.exploration, break_when_any_done=False).reshape(-1)
    batch = batch.select(*learner.keys.replay)

    def actor() -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in learner.actor_net.state_dict().items()}

    expected = actor()
    for _ in range(3):
        learner.update(batch)
        expected = {k: v + 0.25 * (actor()[k] - v) for k, v in expected.items()}
    averaged = learner.policy_state()
    assert averaged is not None and averaged.keys() == expected.keys()
    for k in expected:
        torch.testing.assert_close(averaged[k], expected[k], rtol=1e-6, atol=1e-7)
    assert any(not torch.equal(averaged[k], actor()[k]) for k in expected)  # an average, not the actor
    # a checkpoint round trip keeps it
    clone = build_learner(tiny_cfg("batched", **{"agent.policy_ema_tau": 0.25}))
    clone.load_state_dict(learner.state_dict())
    assert all(torch.equal(clone.policy_state()[k], averaged[k]) for k in averaged)
    for built in (learner, clone):
        built.env.close()
    off = build_learner(tiny_cfg("batched"))
    assert off.policy_state() is None and "policy_ema" not in off.state_dict()
    off.env.close()

    over = {"agent.policy_ema_tau": 0.05, "trainer.validation_cycles": ["learning_fixed"],
            "trainer.validation_socs": [0.28],
            "trainer.validation_ref_shifts": list(default_config().trainer.validation_ref_shifts)}
    trainer = Trainer(tiny_cfg("batched", **over), tmp_path / "run")
    trainer.train()
    kept = trainer.best
    assert kept is not None
    final = trainer.eval_history[-1]
    averaged = trainer.learner.policy_state()
    shift = final["ref_shift"]  # the validation drives each policy at its best target
    soc_end = simulate(controller_from_learner(trainer.learner, actor_state=averaged, soc_ref_shift=shift),
                       "learning_fixed", 0.28, record="summary").summary["soc_end"]
    online = simulate(controller_from_learner(trainer.learner, soc_ref_shift=shift), "learning_fixed", 0.28,
                      record="summary").summary["soc_end"]
    # (to the last bits of the actor's matmul, which rounds by the batch size of the validation call)
    assert final["learning_fixed@0.28"]["soc_end"] == pytest.approx(soc_end, abs=1e-9) and soc_end != online
    if kept["episode"] == final["episode"]:
        assert all(torch.equal(kept["actor"][k], averaged[k]) for k in averaged)
    trainer.learner.env.close()


def test_a_shifted_target_is_the_env_target_moved_and_batches_per_vehicle() -> None:
    """soc_ref_shift=d: the soc feature is the SoC against initial SoC + d (the same as a fixed soc_ref at
    that value); one shift per vehicle drives each vehicle as alone; a shift with a fixed soc_ref, or
    beyond 0.1, is refused."""
    learner = build_learner(tiny_cfg("batched", **{"env.observation": ["t_dem", "soc", "speed", "accel", "engine_on"]}),
                            seed=1)
    learner.env.close()
    socs, shifts = np.array([0.26, 0.26, 0.3]), np.array([0.0, -0.006, -0.012])
    ctrl = controller_from_learner(learner, soc_ref_shift=shifts)
    batched = simulate(ctrl, "udds", socs, record="summary").summary
    np.testing.assert_array_equal(ctrl._soc_ref, socs + shifts)  # each vehicle's target
    for soc0, shift, summ in zip(socs, shifts, batched):
        alone = simulate(controller_from_learner(learner, soc_ref_shift=float(shift)), "udds", float(soc0)).summary
        # to the last bits of the actor's matmul, which rounds by the batch size
        assert summ["soc_end"] == pytest.approx(alone["soc_end"], rel=1e-9)
        assert summ["fuel_g"] == pytest.approx(alone["fuel_g"], rel=1e-9)
        learner.env_options = learner.env_options.replace(soc_ref=float(soc0 + shift))  # the same target, fixed
        fixed = simulate(controller_from_learner(learner), "udds", float(soc0)).summary
        learner.env_options = learner.env_options.replace(soc_ref=None)
        assert fixed["soc_end"] == alone["soc_end"] and fixed["fuel_g"] == alone["fuel_g"]
    learner.env_options = learner.env_options.replace(soc_ref=0.28)
    with pytest.raises(ValueError, match="soc_ref=0.28 fixes it"):
        controller_from_learner(learner, soc_ref_shift=-0.004)
    learner.env_options = learner.env_options.replace(soc_ref=None)
    with pytest.raises(ValueError, match="within"):
        controller_from_learner(learner, soc_ref_shift=0.2)


def test_a_learned_controller_drives_a_batch_of_cycles_as_each_alone() -> None:
    """The validation's batch (phase orders x SoCs x shifts in one simulate call) gives each vehicle the
    summary of its drive alone (to the last bits of the actor's matmul), with the braking_soc feature too
    (its table per vehicle)."""
    learner = build_learner(tiny_cfg("batched", **{"env.braking_soc": True,
                                                   "env.observation": ["t_dem", "soc", "speed", "accel", "engine_on"]}),
                            seed=4)
    learner.env.close()
    names = ["learning[2,0,1,3]", "learning[3,2,1,0]"]
    soc0, shifts = np.array([0.25, 0.3, 0.28, 0.26]), np.array([0.0, -0.008, -0.004, 0.0])
    ctrl = controller_from_learner(learner, soc_ref_shift=shifts)
    batch = simulate(ctrl, [names[0], names[0], names[1], names[1]], soc0, record="summary").summary
    for i in range(4):
        alone = simulate(controller_from_learner(learner, soc_ref_shift=float(shifts[i])), names[i // 2],
                         np.array([soc0[i]]), record="summary").summary[0]
        assert batch[i].keys() == alone.keys()
        # The actor's float32 matmul rounds by batch size in the last bits, and the drive carries that on:
        # measured up to 1.3e-8 relative (the SoC error, a difference of near values), 1.2e-9 in the fuel.
        for key, value in alone.items():
            assert batch[i][key] == pytest.approx(value, rel=1e-7, abs=1e-7), key


def test_validation_keeps_the_best_target_with_the_policy(tmp_path) -> None:
    """trainer.validation_ref_shifts: each validated policy is scored at its best target (selection_key
    over the shifts, the first of equals); the kept policy keeps that shift, and the final evaluation,
    load_controller and the metrics use it. [0.0] validates at the env's target only."""
    from phev_marl.train.trainer import selection_key

    shifts = [0.0, -0.01, -0.02]
    over = {"trainer.validation_cycles": ["learning_fixed"], "trainer.validation_socs": [0.26, 0.3],
            "trainer.validation_ref_shifts": shifts, "trainer.eval_every": 1, "env.observation": ["t_dem", "soc"]}
    trainer = Trainer(tiny_cfg("batched", **over), tmp_path / "run")
    passed: list = []  # the targets each controller the trainer builds tracks
    build = trainer._controller
    trainer._controller = lambda actor_state=None, shift=0.0: (passed.append(shift), build(actor_state, shift))[1]
    trainer.train()
    kept = trainer.best
    assert kept is not None and kept["ref_shift"] in shifts
    learner = trainer.learner
    # the validation's layout: vehicle i drives SoC i // 3 at shift i % 3 (the same batch, the same floats)
    ctrl = controller_from_learner(learner, actor_state=kept["actor"], soc_ref_shift=np.tile(shifts, 2))
    res = simulate(ctrl, "learning_fixed", np.repeat([0.26, 0.3], 3), record="summary").summary
    per_shift = [{f"learning_fixed@{s:g}": summary_of(res[3 * i + j]) for i, s in enumerate((0.26, 0.3))}
                 for j in range(3)]
    keys = [selection_key(c) for c in per_shift]
    j = min(range(len(shifts)), key=keys.__getitem__)
    assert kept["ref_shift"] == shifts[j] and kept["cases"] == per_shift[j] and kept["score"] == list(keys[j])
    assert all(e["ref_shift"] in shifts for e in trainer.eval_history)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["best_ref_shift"] == kept["ref_shift"]
    assert passed[-1] == kept["ref_shift"]  # the final evaluation of the kept policy (after the last one's)
    assert all(np.array_equal(p, np.tile(shifts, 2)) for p in passed if np.ndim(p) == 1)  # the validations
    loaded = load_controller(tmp_path / "run")
    again = simulate(loaded, "learning_fixed", 0.26, record="summary").summary
    assert loaded._soc_ref[0] == 0.26 + kept["ref_shift"]  # it tracks the kept target
    assert again["soc_end"] == pytest.approx(kept["cases"]["learning_fixed@0.26"]["soc_end"], rel=1e-9)
    assert load_controller(tmp_path / "run", policy="last").soc_ref_shift == 0.0  # the last policy: the env's target
    learner.env.close()


def test_selection_limit_decides_what_counts_as_charge_sustaining() -> None:
    """trainer.selection_soc_error_pct: a policy whose worst validation SoC error exceeds it loses to any
    that stays within it, whatever their fuel; the default is the paper's 5 %."""
    from phev_marl.train.trainer import selection_key

    frugal = {"a": {"soc_error_pct": 3.0, "fuel_corrected_l_per_100km": 2.9}}
    tight = {"a": {"soc_error_pct": 1.0, "fuel_corrected_l_per_100km": 3.1}}
    assert selection_key(frugal) < selection_key(tight)  # both sustain at 5 %: the lower fuel wins
    assert selection_key(tight, 2.5) < selection_key(frugal, 2.5) == (1, 3.0, 2.9)


def test_eval_every_frames_validates_between_episode_ends(tmp_path) -> None:
    """trainer.eval_every_frames=k: besides the start and the end (and trainer.eval_every), the policy is
    validated after the round of updates of every batch that crosses a multiple of k frames, also in the
    middle of the vehicles' episodes; the history records the frames of each validation."""
    over = {"trainer.episodes": 8, "trainer.eval_every_frames": 100, "logger.backend": "none",
            "trainer.validation_cycles": ["learning_fixed"], "trainer.validation_socs": [0.28]}
    Trainer(tiny_cfg("batched", **over), tmp_path / "run").train()
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    hist = m["validation_history"]
    assert [h["frames"] for h in hist] == [0, 100, 200, 300, 320]  # 4 vehicles x 40 steps = 160 frames a round
    assert [h["episode"] for h in hist] == [0, 0, 4, 4, 8]
    assert m["best_episode"] in {h["episode"] for h in hist}


def test_test_cycles_never_change_the_kept_policy(tmp_path, monkeypatch) -> None:
    """The kept policy is chosen on the validation cases only: replacing every test-cycle result
    (UDDS, WLTC) with random numbers changes nothing about which policy is kept."""
    over = {"trainer.episodes": 12, "trainer.eval_every": 4, "logger.backend": "none",
            "trainer.eval_cycles": ["udds", "wltc"], "trainer.validation_cycles": ["learning_fixed"],
            "trainer.validation_socs": [0.28]}
    real = Trainer(tiny_cfg("batched", **over), tmp_path / "real").train()
    rng = np.random.default_rng(0)

    def stub(self, step, actor_state=None, tag="eval", soc_ref_shift=0.0):
        return {str(c): {k: float(rng.uniform(0.0, 100.0)) for k in SUMMARY_KEYS} for c in self.cfg.trainer.eval_cycles}

    monkeypatch.setattr(Trainer, "evaluate", stub)
    stubbed = Trainer(tiny_cfg("batched", **over), tmp_path / "stubbed").train()
    m_real = json.loads((tmp_path / "real" / "metrics.json").read_text())
    m_stub = json.loads((tmp_path / "stubbed" / "metrics.json").read_text())
    assert [v["episode"] for v in m_real["validation_history"]] == [0, 4, 8, 12]
    assert real.best_episode == stubbed.best_episode == m_real["best_episode"]
    assert m_real["best_validation"] == m_stub["best_validation"]
    best = [torch.load(tmp_path / d / "checkpoints" / "last.pt", weights_only=False)["best"]["actor"]
            for d in ("real", "stubbed")]
    assert all(torch.equal(best[0][k], best[1][k]) for k in best[0])
    assert m_real["eval"] != m_stub["eval"]  # the test-cycle numbers did differ


def test_short_training_on_a_tiny_cycle_improves_the_validation_score(tmp_path) -> None:
    """Learning, not only running: 64 episodes of a 200 s cycle (16 vehicles, 632 updates, a few
    seconds) take the validation score of the untrained policy (it charges hard: SoC error 43 % with
    the default env) to a kept policy with at most half that worst SoC error (6.4 % when written).
    With the actors frozen (lr 1e-12) the score never moves and this fails (checked when written)."""
    from phev_marl import cycles

    cyc = cycles.load("learning_fixed").segment(0, 200.0)
    csv = tmp_path / "tiny.csv"
    csv.write_text("time_s,speed_kmh\n" + "".join(f"{i},{v * 3.6:.6f}\n" for i, v in enumerate(cyc.speed_mps)))
    n = 16
    over = {"env.cycle": str(csv), "trainer.validation_cycles": [str(csv)], "trainer.validation_socs": [0.28],
            "trainer.episodes": 64, "trainer.max_episode_steps": None, "env.num_envs": n, "trainer.eval_every": n,
            "trainer.frames_per_batch": 10 * n, "trainer.learning_starts": 256, "trainer.updates_per_batch": 8,
            "logger.backend": "none", "trainer.eval_cycles": ["hwfet"], "agent.batch_size": 128,
            "env.charge_ceiling": None}  # the learning itself: no ceiling capping the untrained policy's charge
    result = Trainer(tiny_cfg("batched", **over), tmp_path / "run").train()
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    untrained = m["validation_history"][0]
    assert untrained["episode"] == 0 and untrained["score"][0] == 1 and untrained["score"][1] > 20.0
    kept = next(h for h in m["validation_history"] if h["episode"] == result.best_episode)
    assert result.best_episode > 0
    worst = max(v["soc_error_pct"] for k, v in kept.items() if "@" in k)
    assert worst < 0.5 * untrained["score"][1]


def test_validation_rejects_test_cycles() -> None:
    with pytest.raises(Exception, match="test cycle of Table 8"):
        tiny_cfg(**{"trainer.validation_cycles": ["wltc"]})


def test_multi_agent_critic_inputs() -> None:
    """IDDPG critics see one agent's obs+action; MADDPG critics see both agents'."""
    torch.manual_seed(0)
    for critic, expected in (("independent", 3), ("centralised", 6)):
        learner = build_learner(tiny_cfg(**{"agent.critic": critic, "env.observation": ["t_dem", "soc"]}))
        w = learner.critic.module.weight(0)  # [n_agents, in, out] of the first layer
        assert w.shape[1] == expected, critic
        learner.env.close()


def test_actor_copies_match_torchrl_policy() -> None:
    """Evaluation runs plain copies of the actor MLPs; they equal TanhDelta's deterministic output."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from phev_marl.envs.observation import OBSERVATION_FEATURES

    torch.manual_seed(0)
    for system in ("multi", "single", "joint"):
        learner = build_learner(tiny_cfg(**{"agent.system": system}))
        ctrl = controller_from_learner(learner)
        n_obs = sum(OBSERVATION_FEATURES[name] for name in learner.observation_features)
        x = torch.rand(7, n_obs) * 2 - 1
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            if system == "multi":
                td = TensorDict({"agents": TensorDict({"observation": x.unsqueeze(1).expand(7, 2, n_obs)},
                                                      batch_size=[7, 2])}, batch_size=[7])
                ref = learner.policy(td)["agents", "action"][..., 0]
            else:
                ref = learner.policy(TensorDict({"observation": x}, batch_size=[7]))["action"]
        fast = torch.as_tensor(ctrl.actions(x.numpy()))
        if system == "single":
            assert torch.allclose(fast[:, 0], ref[:, 0].double(), atol=1e-6)
            assert torch.all(fast[:, 1] == 1.0)
        else:
            assert torch.allclose(fast, ref.double(), atol=1e-6), system
        learner.env.close()


@pytest.mark.parametrize("activation", ["relu", "tanh"])  # biases folded into the weights, and not
def test_policy_controller_runs_each_agent_on_its_own_observation(activation: str) -> None:
    """With agent features observed the two agents see different inputs; the numpy inference of
    PolicyController gives each its own (NumpyActor.per_agent), as the TorchRL policy does."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from phev_marl import cycles

    torch.manual_seed(0)
    learner = build_learner(tiny_cfg(**{"env.observation": ["t_dem", "soc", "agent_id", "own_prev_action"],
                                        "agent.activation": activation}))
    ctrl = controller_from_learner(learner)
    ctrl.reset(7, cycles.load("udds").segment(0, 10), load_vehicle())
    ctrl._prev[:] = np.random.default_rng(0).uniform(-1, 1, (7, 2))
    x = (np.random.default_rng(1).uniform(-1, 1, (7, 4))).astype(np.float32)
    x[:] = ctrl.agent_observation(x, 0)
    x2 = ctrl.agent_observation(x, 1)
    assert not np.array_equal(x, x2)
    obs = torch.from_numpy(np.stack([x, x2], axis=1))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = TensorDict({"agents": TensorDict({"observation": obs}, batch_size=[7, 2])}, batch_size=[7])
        ref = learner.policy(td)["agents", "action"][..., 0]
    assert torch.allclose(torch.as_tensor(ctrl.actions(x)), ref.double(), atol=1e-6)
    learner.env.close()


def test_actor_loss_leaves_critic_gradients_zero_and_targets_move_by_tau() -> None:
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg())
    batch = learner.env.rollout(64, learner.exploration, break_when_any_done=False).select(*learner.keys.replay)
    losses = learner.loss(batch)
    learner.actor_optim.zero_grad()
    learner.critic_optim.zero_grad()
    losses["loss_actor"].backward()
    critic_grads = [p.grad for p in learner.loss.value_network_params.flatten_keys().values()]
    assert all(g is None or torch.count_nonzero(g) == 0 for g in critic_grads)
    actor_grads = [p.grad for p in learner.loss.actor_network_params.flatten_keys().values()]
    assert any(g is not None and torch.count_nonzero(g) > 0 for g in actor_grads)
    # One update: each target moves exactly tau of the way to the updated online parameters.
    tau = 0.005  # tiny_cfg keeps the default agent.tau
    before = learner.loss.target_value_network_params.clone()
    learner.update(batch)
    online = learner.loss.value_network_params
    after = learner.loss.target_value_network_params
    for key, old in before.flatten_keys().items():
        expected = (1 - tau) * old + tau * online.flatten_keys()[key]
        assert torch.allclose(after.flatten_keys()[key], expected, atol=1e-6), key
    learner.env.close()


def _ou_trace(learner, steps: int):
    """The OU noise state over ``steps`` steps from an episode start: (steps, processes), and the last td."""
    td = learner.policy(learner.env.reset())
    td.set("is_init", torch.ones_like(td["is_init"]))
    states = []
    with torch.no_grad():
        for _ in range(steps):
            td = learner.ou(td)
            states.append(td["_ou_prev_noise"].reshape(-1).clone())
            td.set("is_init", torch.zeros_like(td["is_init"]))
    return torch.stack(states).numpy(), td


def test_ou_noise_independent_across_agents() -> None:
    """One OU module covers both agents with one process per agent; the processes are independent.

    (Two OU modules would share their state keys and produce the same noise: correlation ~1.)
    """
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg(**{"agent.noise.theta": 0.15, "agent.noise.dt": 0.05}))
    noise, _ = _ou_trace(learner, 3000)
    assert noise.shape[1] == 2, "one noise process per agent"
    inc = np.diff(noise, axis=0)
    assert np.std(inc[:, 0]) > 0 and np.std(inc[:, 1]) > 0
    assert abs(np.corrcoef(inc.T)[0, 1]) < 0.1
    assert not np.allclose(noise[:, 0], noise[:, 1])
    learner.env.close()


def test_ou_noise_per_vehicle_and_agent_resets_at_each_vehicles_episode_start() -> None:
    """On the batched backend each vehicle and each agent has its own OU process; a vehicle's episode
    start (``is_init``) restarts only its own processes."""
    torch.manual_seed(0)
    learner = build_learner(tiny_cfg("batched", **{"agent.noise.theta": 0.15, "agent.noise.dt": 0.05}))
    noise, td = _ou_trace(learner, 2000)
    with torch.no_grad():
        assert noise.shape[1] == 8, "one process per vehicle and agent"
        corr = np.corrcoef(np.diff(noise, axis=0).T)
        assert np.max(np.abs(corr - np.eye(8))) < 0.15
        steps_before = td["_ou_steps"].reshape(4, -1)[:, 0].clone()
        is_init = torch.zeros_like(td["is_init"])
        is_init[2] = True
        td.set("is_init", is_init)
        td = learner.ou(td)
    steps_after = td["_ou_steps"].reshape(4, -1)[:, 0]
    assert steps_after[2] < steps_before[2]
    assert torch.all(steps_after[[0, 1, 3]] == steps_before[[0, 1, 3]] + 1)
    learner.env.close()


@pytest.mark.parametrize("backend", ["pettingzoo", "batched"])
def test_same_seed_gives_identical_weights(tmp_path, backend) -> None:
    cfg = tiny_cfg(backend, **{"trainer.episodes": 2, "logger.backend": "none", "trainer.eval_cycles": ["udds"]})
    states = []
    for name in ("a", "b"):
        Trainer(cfg, tmp_path / name).train()
        states.append(torch.load(tmp_path / name / "checkpoints" / "last.pt", weights_only=False))
    assert states[0]["updates"] == states[1]["updates"] > 0
    w0, w1 = states[0]["learner"]["loss"], states[1]["learner"]["loss"]
    assert w0.keys() == w1.keys()
    assert all(torch.equal(w0[k], w1[k]) for k in w0)
    other = tiny_cfg(backend, **{"trainer.episodes": 2, "logger.backend": "none", "seed": 1})
    Trainer(other, tmp_path / "c").train()
    w2 = torch.load(tmp_path / "c" / "checkpoints" / "last.pt", weights_only=False)["learner"]["loss"]
    assert not all(torch.equal(w0[k], w2[k]) for k in w0)


def test_episode_update_schedule(tmp_path) -> None:
    cfg = tiny_cfg(**{"trainer.update_schedule": "episode", "trainer.updates_per_frame": 0.5,
                      "logger.backend": "none", "trainer.episodes": 2, "agent.batch_size": 16})
    Trainer(cfg, tmp_path / "run").train()
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    # Updates happen at the end of each episode: 40 steps * 0.5 = 20 per episode once the buffer is warm.
    assert [h["updates"] for h in metrics["history"]] == [20, 20]


# -- logging, checkpoints, resume -----------------------------------------------------------------


TRAIN_TAGS = ["train/reward/mg1", "train/reward/mg2", "train/reward/total", "train/fuel_l_per_100km",
              "train/fuel_corrected_l_per_100km", "train/soc_end", "train/soc_error_pct", "train/loss_actor",
              "train/loss_critic", "train/ou_eps", "train/frames_per_s", "train/wall_time_s"]
EVAL_TAGS = [f"eval/udds/{k}" for k in SUMMARY_KEYS]
VAL_TAGS = [f"val/mean/{k}" for k in SUMMARY_KEYS] + ["val/fuel_corrected_l_per_100km"]


def test_tensorboard_scalars_figures_and_hparams(tmp_path) -> None:
    cfg = tiny_cfg(**{"logger.figures": True, "trainer.eval_every": 2})
    Trainer(cfg, tmp_path / "run").train()
    scalars, tags = _scalars(tmp_path / "run" / "tb")
    for tag in TRAIN_TAGS:
        assert tag in scalars, tag
        assert [s for s, _ in scalars[tag]] == ([2, 3] if "loss" in tag else [1, 2, 3]), tag
    for tag in EVAL_TAGS:  # the test cycle: before training and at the end (the kept policy)
        assert [s for s, _ in scalars[tag]] == [0, 3], tag
        assert [s for s, _ in scalars[tag.replace("eval/", "eval_last/")]] == [3], tag
    for tag in VAL_TAGS:  # the validation: before training, every 2 episodes, at the end
        assert [s for s, _ in scalars[tag]] == [0, 2, 3], tag
    assert not [t for t in scalars if t.startswith("val/learning")]  # per case: only with logger.per_case_scalars
    assert "eval/udds/soc_and_engine" in tags["images"]
    assert not [p for p in (tmp_path / "run" / "tb").iterdir() if p.is_dir()], "hparams sit in the run itself"
    assert "_hparams_/experiment" in _hparams_plugin(tmp_path / "run" / "tb")
    assert (tmp_path / "run" / "config.yaml").is_file()


def _hparams_plugin(log_dir: Path) -> dict[str, object]:
    """The hparams plugin data of the run in ``log_dir``, parsed: {summary tag: HParamsPluginData}."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    return {tag: plugin_data_pb2.HParamsPluginData.FromString(content)
            for tag, content in acc.PluginTagToContent("hparams").items()}


def test_hparams_share_the_run_with_its_scalars_and_name_the_final_metrics(tmp_path) -> None:
    """The HParams dashboard: the config and the metric infos (same-SoC gap to DP, corrected fuel and SoC
    error per test cycle, convergence episode) in the run's own event files, the values as its scalars."""
    from phev_marl.train.trainer import hparam_metrics

    cfg = tiny_cfg(**{"trainer.compare_baselines": True, "trainer.convergence_window": 2,
                      "trainer.convergence_band": 10.0})
    result = Trainer(cfg, tmp_path / "run").train()
    log_dir = tmp_path / "run" / "tb"
    assert not [p for p in log_dir.iterdir() if p.is_dir()], "no separate <run>/tb/<timestamp> hparams run"
    plugin = _hparams_plugin(log_dir)
    assert set(plugin) == {"_hparams_/experiment", "_hparams_/session_start_info", "_hparams_/session_end_info"}
    names = [m.name.tag for m in plugin["_hparams_/experiment"].experiment.metric_infos]
    assert names == hparam_metrics(cfg) == ["final/udds/gap_to_dp_same_soc_pct",
                                            "final/udds/fuel_total_corrected_l_per_100km",
                                            "final/udds/soc_error_pct", "final/convergence_episode"]
    assert all(m.name.group == "" for m in plugin["_hparams_/experiment"].experiment.metric_infos)  # this run
    start = plugin["_hparams_/session_start_info"].session_start_info.hparams
    assert start["agent.actor_lr"].number_value == pytest.approx(float(cfg.agent.actor_lr))
    assert start["agent.system"].string_value == "multi"
    assert plugin["_hparams_/session_end_info"].session_end_info.status == 1  # STATUS_SUCCESS
    scalars, _ = _scalars(log_dir)
    for name in names:  # every metric is a scalar of the same run, logged once at the last episode
        assert [s for s, _ in scalars[name]] == [3], name
    m = result.eval["udds"]
    assert scalars["final/udds/fuel_total_corrected_l_per_100km"][0][1] == pytest.approx(
        m["fuel_total_corrected_l_per_100km"], rel=1e-6)
    assert scalars["final/udds/soc_error_pct"][0][1] == pytest.approx(m["soc_error_pct"], rel=1e-6)
    assert scalars["final/convergence_episode"][0][1] == result.convergence_episode
    gap = scalars["final/udds/gap_to_dp_same_soc_pct"][0][1]
    assert np.isnan(gap) == np.isnan(result.gap_to_dp_same_soc_pct["udds"])
    if not np.isnan(gap):
        assert gap == pytest.approx(result.gap_to_dp_same_soc_pct["udds"], rel=1e-6)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(metrics["gap_to_dp_same_soc_pct"]) == {"udds"}


class _Killed(Exception):
    pass


def test_resume_continues_counter_and_logs(tmp_path, monkeypatch) -> None:
    """A run killed after logging episode 3 but before its checkpoint resumes from episode 2's checkpoint;
    the logs then hold episodes 1..5 once each (no gap, no duplicate)."""
    run = tmp_path / "run"
    cfg = tiny_cfg(**{"trainer.episodes": 5})
    trainer = Trainer(cfg, run)
    original = Trainer._save_checkpoint

    def save_then_die(self):
        if self.episode == 3:
            raise _Killed
        original(self)

    monkeypatch.setattr(Trainer, "_save_checkpoint", save_then_die)
    with pytest.raises(_Killed):
        trainer.train()
    monkeypatch.setattr(Trainer, "_save_checkpoint", original)
    killed, _ = _scalars(run / "tb")
    assert [s for s, _ in killed["train/reward/mg1"]] == [1, 2, 3], "a killed run keeps what it logged"
    assert json.loads((run / "metrics.json").read_text())["episodes"] == 3

    resumed = Trainer(tiny_cfg(**{"trainer.episodes": 5, "trainer.resume": True}), run)
    assert resumed.episode == 2
    result = resumed.train()
    assert result.episodes == 5
    scalars, _ = _scalars(run / "tb")
    for tag in ("train/reward/mg1", "train/fuel_corrected_l_per_100km"):
        assert [s for s, _ in scalars[tag]] == [1, 2, 3, 4, 5], tag
    metrics = json.loads((run / "metrics.json").read_text())
    assert [h["episode"] for h in metrics["history"]] == [1, 2, 3, 4, 5]
    assert [e["episode"] for e in metrics["validation_history"]] == [0, 5]
    # Frames continue from the checkpoint (episode 2: 80 frames) with 40 per episode.
    assert [h["frames"] for h in metrics["history"]] == [40, 80, 120, 160, 200]
    # One hparams session over both processes: the first one's start, the resumed one's end and metrics.
    plugin = _hparams_plugin(run / "tb")
    assert set(plugin) == {"_hparams_/experiment", "_hparams_/session_start_info", "_hparams_/session_end_info"}
    assert [s for s, _ in scalars["final/udds/soc_error_pct"]] == [5]


def test_resume_and_fresh_run_guards(tmp_path) -> None:
    with pytest.raises(TrainerError, match=r"trainer.resume=true but .*last.pt does not exist"):
        Trainer(tiny_cfg(**{"trainer.resume": True}), tmp_path / "empty")
    cfg = tiny_cfg(**{"trainer.episodes": 1, "logger.backend": "none"})
    Trainer(cfg, tmp_path / "run").train()
    with pytest.raises(TrainerError, match=r"already holds a run"):
        Trainer(cfg, tmp_path / "run")


def test_load_controller_without_checkpoint_names_run_dir(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"run dir .*nothing.* does not exist"):
        load_controller(tmp_path / "nothing")
    (tmp_path / "bare").mkdir()
    with pytest.raises(ValueError, match=r"run dir .*bare.* has no checkpoint"):
        load_controller(tmp_path / "bare")


def test_convergence_episode() -> None:
    assert convergence_episode([1.0, 2.0], window=5, band=0.05) is None
    assert convergence_episode([-100.0] * 3 + [-10.0] * 10, window=2, band=0.05) == 5
    assert convergence_episode([-10.0] * 6, window=3, band=0.05) == 3


# -- CLI ------------------------------------------------------------------------------------------


def _cli(args: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "phev_marl.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_cli_smoke_train_then_evaluate(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    proc = _cli(["train", "trainer=smoke", *ONE_CASE, "env.num_envs=4", "trainer.frames_per_batch=40",
                 "trainer.eval_cycles=[udds]", "logger.figures=false", f"hydra.run.dir={run}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "multi-agent" in proc.stdout and "udds" in proc.stdout
    assert "[torchrl]" not in proc.stdout and "\033[" not in proc.stdout  # TorchRL's coloured INFO lines
    for name in ("config.yaml", ".hydra/config.yaml", ".hydra/overrides.yaml", "metrics.json",
                 "checkpoints/last.pt"):
        assert (run / name).is_file(), name
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=wltc", "initial_soc=0.28"]) == 0  # in this process
    out = capsys.readouterr().out
    assert "wltc" in out and "corrected" in out


def test_submitit_local_sweep(tmp_path) -> None:
    """A 2-job multirun on the submitit_local launcher (each job a smoke run)."""
    sweep = tmp_path / "sweep"
    proc = _cli(["train", "-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
                 "trainer=smoke", *ONE_CASE, "env.num_envs=4", "trainer.frames_per_batch=40", "trainer.episodes=1",
                 "trainer.eval_cycles=[udds]", "logger.figures=false",
                 "seed=0,1", f"hydra.sweep.dir={sweep}"], tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for job in ("0", "1"):
        metrics = json.loads((sweep / job / "metrics.json").read_text())
        assert metrics["episodes"] == 1
    seeds = [OmegaConf.load(sweep / job / "config.yaml").seed for job in ("0", "1")]
    assert seeds == [0, 1]
    # submitit's files in one folder, named by job id (conf/hydra/launcher/submitit_local.yaml), no literal %j
    files = [p.name for p in (sweep / ".submitit").iterdir()]
    assert "%j" not in files and sum(name.endswith("_log.out") for name in files) == 2, files


@pytest.mark.parametrize("braking_soc", [False, True])
def test_policy_controller_sees_exactly_the_env_observation(braking_soc: bool) -> None:
    """Evaluation (PolicyController through simulate) builds the same observations as the env, for every
    feature and both agents, including the SoC (with ``braking_soc``, plus what a stop would return),
    the previous actions, the engine's on/off state and the agent features (agent_id,
    own_prev_action), which differ between mg1 and mg2."""
    from phev_marl import cycles
    from phev_marl.envs import multimode_phev_v0
    from phev_marl.envs.rules import sim_commands
    from phev_marl.train.policy import PolicyController

    features = ["t_dem", "soc", "speed", "accel", "prev_actions", "progress", "engine_on", "agent_id",
                "own_prev_action"]
    cyc = cycles.load("udds").segment(0, 150)
    rng = np.random.default_rng(4)
    commands = rng.uniform(-1, 1, size=(cyc.n_steps, 2))
    commands[::5, 0] = -1.0  # the engine stops now and then
    options = EnvOptions.preset("paper", observation=features, braking_soc=braking_soc)  # the plain MG1 mapping
    env = multimode_phev_v0.parallel_env(options, cycle=cyc, initial_soc=0.3)
    obs, _ = env.reset(seed=0)
    seen_env, seen_env2 = [], []
    for u in commands:
        seen_env.append(obs["mg1"].copy())
        seen_env2.append(obs["mg2"].copy())
        obs, *_ = env.step({"mg1": np.array([u[0]], np.float32), "mg2": np.array([u[1]], np.float32)})

    class Probe(PolicyController):
        def __init__(self) -> None:
            super().__init__([torch.nn.Linear(10, 1), torch.nn.Linear(10, 1)], "multi", options, torch.tensor(-1.0),
                             torch.tensor(1.0))
            self.seen: list[np.ndarray] = []
            self.seen2: list[np.ndarray] = []

        def __call__(self, o):
            self.seen.append(self.observe(o)[0].copy())
            self.seen2.append(self.agent_observation(self.observe(o), 1)[0].copy())
            u = commands[o.step].astype(np.float32).astype(np.float64)  # the env sees float32 actions
            self._prev[0] = u
            c1, c2 = sim_commands(u[0], u[1])
            return np.array([c1]), np.array([c2])

    probe = Probe()
    simulate(probe, cyc, 0.3)
    np.testing.assert_array_equal(np.array(probe.seen), np.array(seen_env))
    np.testing.assert_array_equal(np.array(probe.seen2), np.array(seen_env2))
    env1, env2 = np.array(seen_env), np.array(seen_env2)  # columns: t_dem soc speed accel prev(2) progress ...
    assert {-1.0, 1.0} <= set(env1[:, 7].tolist())  # engine_on
    assert set(env1[:, 8]) == {-1.0} and set(env2[:, 8]) == {1.0}  # agent_id
    np.testing.assert_array_equal(env1[:, 9], env1[:, 4])  # own_prev_action: mg1's column of prev_actions
    np.testing.assert_array_equal(env2[:, 9], env2[:, 5])  # ... and mg2's
    np.testing.assert_array_equal(np.delete(env1, [8, 9], axis=1), np.delete(env2, [8, 9], axis=1))
    assert not np.array_equal(env1[1:, 9], env2[1:, 9])
    # The soc column with braking_soc: the plain env's feature plus the braking SoC of the sample speed.
    v = cyc.speed_mps[:cyc.n_steps]
    moving = v > 10.0
    if braking_soc:  # the stop's SoC (0.0005-0.002 here) shows in the feature
        plain = multimode_phev_v0.parallel_env(options.replace(braking_soc=False), cycle=cyc, initial_soc=0.3)
        o, _ = plain.reset(seed=0)
        first_moving = int(np.flatnonzero(moving)[0])
        for k, u in enumerate(commands[:first_moving]):
            o, *_ = plain.step({"mg1": np.array([u[0]], np.float32), "mg2": np.array([u[1]], np.float32)})
        expect = o["mg1"][1] + np.float32(env.core.vehicle.braking_soc(v[first_moving]) / 0.1)
        assert seen_env[first_moving][1] == pytest.approx(float(expect), abs=1e-6)
        assert seen_env[first_moving][1] != o["mg1"][1]


@pytest.mark.slow
def test_tensorboard_hparams_backend_lists_two_runs_with_their_metrics(tmp_path) -> None:
    """TensorBoard's own HParams backend (as the dashboard queries it) over a logdir of two runs: one
    row per run with its swept hparam and the declared final metrics (uses TensorBoard internals:
    tensorboard.plugins.hparams, checked with tensorboard 2.22)."""
    from tensorboard import context
    from tensorboard.backend.event_processing import data_provider, plugin_event_multiplexer
    from tensorboard.plugins import base_plugin
    from tensorboard.plugins.hparams import api_pb2, hparams_plugin, list_session_groups

    for i, lr in enumerate([1e-4, 3e-4]):
        Trainer(tiny_cfg(**{"trainer.compare_baselines": True, "agent.actor_lr": lr, "seed": i}),
                tmp_path / f"job{i}").train()
    mux = plugin_event_multiplexer.EventMultiplexer()
    mux.AddRunsFromDirectory(str(tmp_path))
    mux.Reload()
    tb = base_plugin.TBContext(logdir=str(tmp_path), multiplexer=mux,
                               data_provider=data_provider.MultiplexerDataProvider(mux, str(tmp_path)))
    backend = hparams_plugin.HParamsPlugin(tb)._context
    rctx = context.RequestContext()
    exp = backend.experiment_from_metadata(rctx, "", True, backend.hparams_metadata(rctx, ""),
                                           backend.hparams_from_data_provider(rctx, "", None))
    assert [m.name.tag for m in exp.metric_infos] == ["final/udds/gap_to_dp_same_soc_pct",
                                                      "final/udds/fuel_total_corrected_l_per_100km",
                                                      "final/udds/soc_error_pct", "final/convergence_episode"]
    req = api_pb2.ListSessionGroupsRequest(start_index=0, slice_size=10)
    req.allowed_statuses.extend([api_pb2.STATUS_UNKNOWN, api_pb2.STATUS_SUCCESS, api_pb2.STATUS_FAILURE,
                                 api_pb2.STATUS_RUNNING])
    req.col_params.add().hparam = "agent.actor_lr"
    for m in exp.metric_infos:
        req.col_params.add().metric.CopyFrom(m.name)
    groups = list_session_groups.Handler(rctx, backend, "", req).run().session_groups
    assert sorted(g.name for g in groups) == ["job0/tb", "job1/tb"]
    by_name = {g.name: g for g in groups}
    for i, lr in enumerate([1e-4, 3e-4]):
        g = by_name[f"job{i}/tb"]
        assert g.hparams["agent.actor_lr"].number_value == pytest.approx(lr)
        m = json.loads((tmp_path / f"job{i}" / "metrics.json").read_text())["eval"]["udds"]
        values = {v.name.tag: v.value for v in g.metric_values}
        assert values["final/udds/fuel_total_corrected_l_per_100km"] == pytest.approx(
            m["fuel_total_corrected_l_per_100km"], rel=1e-6)


@pytest.mark.parametrize("min_on_s", [0, 12])
def test_policy_controller_applies_the_envs_mg1_mapping(min_on_s: int) -> None:
    """With the MG1 hysteresis, minimum load and minimum run time, evaluation (PolicyController through
    simulate) drives exactly the episode the env drives for the same actions: same fuel, SoC and engine
    starts."""
    from phev_marl import cycles
    from phev_marl.envs import multimode_phev_v0
    from phev_marl.train.policy import PolicyController

    cyc = cycles.load("udds").segment(0, 300)
    rng = np.random.default_rng(6)
    commands = np.stack([rng.uniform(-1.0, -0.5, cyc.n_steps), rng.uniform(0.0, 1.0, cyc.n_steps)], axis=1)
    commands = commands.astype(np.float32).astype(np.float64)  # the env sees float32 actions
    kw = dict(mg1_start_threshold=0.15, mg1_min_load=0.25, mg1_min_on_s=min_on_s)
    env = multimode_phev_v0.parallel_env(cycle=cyc, initial_soc=0.3, preset="paper", **kw)
    env.reset(seed=0)
    for u in commands:
        _, _, _, _, infos = env.step({"mg1": np.array([u[0]], np.float32), "mg2": np.array([u[1]], np.float32)})

    class Scripted(PolicyController):
        def actions(self, x: np.ndarray) -> np.ndarray:
            self.k = getattr(self, "k", -1) + 1
            return commands[self.k][None, :]

    ctrl = Scripted([torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)], "multi", EnvOptions.preset("paper", **kw),
                    torch.tensor(-1.0), torch.tensor(1.0))
    summary = simulate(ctrl, cyc, 0.3).summary
    info = infos["mg1"]
    assert summary["engine_starts"] == info["engine_starts"] > 3
    assert summary["soc_end"] == info["soc"]
    assert summary["fuel_total_g"] == pytest.approx(info["fuel_total_g"], rel=1e-12)
    # The plain mapping drives a different episode with the same actions (the test can fail).
    plain = simulate(Scripted([torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)], "multi", EnvOptions.preset("paper"),
                              torch.tensor(-1.0), torch.tensor(1.0)), cyc, 0.3).summary
    assert plain["engine_starts"] != info["engine_starts"]


@pytest.mark.parametrize("braking_soc", [False, True])
def test_policy_controller_applies_the_envs_charge_ceiling(braking_soc: bool) -> None:
    """With ``charge_ceiling``, evaluation (PolicyController through simulate) drives exactly the episode
    the env drives for the same charging actions, the ceiling's hysteresis included; without it the same
    actions charge far beyond it (the test can fail)."""
    from phev_marl import cycles
    from phev_marl.envs import multimode_phev_v0
    from phev_marl.train.policy import PolicyController

    cyc = cycles.load("us06").segment(0, 400)
    rng = np.random.default_rng(7)
    commands = np.stack([rng.uniform(-0.2, 1.0, cyc.n_steps), rng.uniform(-1.0, 0.5, cyc.n_steps)], axis=1)
    commands = commands.astype(np.float32).astype(np.float64)  # the env sees float32 actions
    kw = dict(mg1_start_threshold=0.1, mg1_min_load=0.35, mg1_min_on_s=30, charge_ceiling=0.006,
              braking_soc=braking_soc)
    env = multimode_phev_v0.parallel_env(cycle=cyc, initial_soc=0.3, preset="paper", charge_ceiling_in_training=True,
                                         **kw)
    env.reset(seed=0)
    socs = []
    for u in commands:
        _, _, _, _, infos = env.step({"mg1": np.array([u[0]], np.float32), "mg2": np.array([u[1]], np.float32)})
        socs.append(infos["mg1"]["soc"])

    class Scripted(PolicyController):
        def actions(self, x: np.ndarray) -> np.ndarray:
            self.k = getattr(self, "k", -1) + 1
            return commands[self.k][None, :]

    def drive(**options):
        ctrl = Scripted([torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)], "multi", EnvOptions.preset("paper", **options),
                        torch.tensor(-1.0), torch.tensor(1.0))
        return simulate(ctrl, cyc, 0.3, record=["soc"])

    guarded = drive(**kw)
    info = infos["mg1"]
    assert guarded.summary["soc_end"] == info["soc"]
    assert guarded.summary["engine_starts"] == info["engine_starts"]
    assert guarded.summary["fuel_total_g"] == pytest.approx(info["fuel_total_g"], rel=1e-12)
    np.testing.assert_array_equal(np.asarray(guarded.trace["soc"]).ravel(), socs)  # the SoC after each step
    seen = np.asarray(socs) + env.core.vehicle.braking_soc(cyc.speed_mps[1:])
    assert seen.max() < 0.306 + 0.003  # at most a step's charge above the ceiling
    plain = drive(**{**kw, "charge_ceiling": None})
    assert np.asarray(plain.trace["soc"]).max() > 0.33


def test_callbacks_see_every_step_of_the_loop(tmp_path) -> None:
    """Trainer(callbacks=[...]): the hooks run in the loop's order and see its counts (each batch,
    each round of updates, each episode end, each evaluation and validation)."""
    from phev_marl.train.callbacks import Callback

    class Record(Callback):
        def __init__(self) -> None:
            self.calls: list[tuple] = []

        def on_train_start(self) -> None:
            self.calls.append(("start", self.trainer.episode))

        def on_batch_collected(self, batch) -> None:
            self.calls.append(("batch", int(batch.numel())))

        def on_train_step(self, losses) -> None:
            self.calls.append(("updates", len(losses)))

        def on_evaluation_end(self, tag, results) -> None:
            self.calls.append(("eval", tag, sorted(results)))

        def on_validation_end(self, step, cases, kept) -> None:
            self.calls.append(("val", step, kept))

        def on_episodes_end(self, records) -> None:
            self.calls.append(("episodes", [r.episode for r in records]))

        def on_train_end(self) -> None:
            self.calls.append(("end", self.trainer.episode))

    rec = Record()
    trainer = Trainer(tiny_cfg("batched", **{"logger.backend": "none", "trainer.episodes": 8}), tmp_path / "run",
                      callbacks=[rec])
    res = trainer.train()
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    calls = rec.calls
    assert calls[:3] == [("eval", "eval", ["udds"]), ("val", 0, True), ("start", 0)]  # before the loop
    assert calls[-5:-1] == [("val", 8, calls[-5][2]), ("eval", "eval_last", ["udds"]), ("eval", "eval", ["udds"]),
                            ("episodes", [5, 6, 7, 8])] and calls[-1] == ("end", 8)
    assert sum(c[1] for c in calls if c[0] == "batch") == m["frames"] == res.frames
    assert sum(c[1] for c in calls if c[0] == "updates") == m["updates"] > 0
    assert [e for c in calls if c[0] == "episodes" for e in c[1]] == list(range(1, 9))
    assert [c[1] for c in calls if c[0] == "val"] == [h["episode"] for h in m["validation_history"]]
    kept = [c[1] for c in calls if c[0] == "val" and c[2]]
    assert kept[-1] == m["best_episode"]
    trainer.learner.env.close()


def test_auto_threads_take_two_cores_but_one_in_a_side_by_side_job_or_on_one_core(monkeypatch) -> None:
    import multiprocessing

    from phev_marl import threads as threads_mod
    from phev_marl.threads import resolve_threads

    assert resolve_threads(3) == 3 and resolve_threads("1") == 1  # an integer is obeyed
    monkeypatch.delenv("SUBMITIT_LOCAL_JOB_ID", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)  # tests/conftest.py caps it at 1
    monkeypatch.setattr(threads_mod.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    assert resolve_threads("auto") == 2
    monkeypatch.setattr(threads_mod.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert resolve_threads("auto") == 1  # one core
    monkeypatch.setattr(threads_mod.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    monkeypatch.setenv("SUBMITIT_LOCAL_JOB_ID", "1234")
    assert resolve_threads("auto") == 1  # a job of submitit_local: its siblings run beside it
    monkeypatch.delenv("SUBMITIT_LOCAL_JOB_ID")
    assert resolve_threads("auto") == 2
    monkeypatch.setattr(multiprocessing, "get_start_method", lambda allow_none=False: "loky")
    assert resolve_threads("auto") == 1  # a job of Hydra's joblib launcher: its siblings share the cores
    assert resolve_threads(2) == 2


def test_the_run_records_its_resolved_thread_count(tmp_path) -> None:
    res = Trainer(tiny_cfg("batched", **{"trainer.num_threads": "auto", "trainer.episodes": 1,
                                         "logger.backend": "none"}), tmp_path / "run").train()
    from phev_marl.threads import resolve_threads

    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert res.episodes == 1 and metrics["num_threads"] == resolve_threads("auto")
    assert torch.get_num_threads() == metrics["num_threads"]


def test_set_threads_limits_torch_numba_and_numpys_blas() -> None:
    """Training's thread settings reach numpy's BLAS too (the validation's NumpyActor runs on it)."""
    import numba
    from threadpoolctl import threadpool_info

    from phev_marl import set_threads

    before = torch.get_num_threads()
    try:
        set_threads(1)
        assert torch.get_num_threads() == 1 and numba.get_num_threads() == 1
        blas = [d for d in threadpool_info() if d["user_api"] == "blas"]
        assert blas and all(d["num_threads"] == 1 for d in blas)
    finally:
        torch.set_num_threads(before)


def test_validation_scalars_are_means_and_cases_are_optional() -> None:
    from phev_marl.train.logging import validation_scalars

    cases = {"learning_fixed@0.28": {"soc_end": 0.27, "soc_error_pct": 1.0},
             "learning_fixed@0.3": {"soc_end": 0.31, "soc_error_pct": 3.0}}
    out = validation_scalars(cases)
    assert out == pytest.approx({"val/mean/soc_end": 0.29, "val/mean/soc_error_pct": 2.0})
    full = validation_scalars(cases, per_case=True)
    assert full["val/learning_fixed@0.3/soc_error_pct"] == 3.0 and len(full) == 2 + 4
    cfg = default_config()
    assert cfg.logger.per_case_scalars is False  # the default: the 252 per-case tags are opt-in


def test_torchrl_info_lines_stay_out_unless_verbose(monkeypatch) -> None:
    import logging

    import torchrl  # noqa: F401  (sets up the torchrl logger with its stdout handler)

    from phev_marl.train.logging import quiet_torchrl

    log = logging.getLogger("torchrl")
    level = log.level
    monkeypatch.delenv("RL_LOGGING_LEVEL", raising=False)
    try:
        for verbose in (True, "torchrl", ["hydra", "torchrl"]):
            log.setLevel(logging.INFO)
            quiet_torchrl(verbose)
            assert log.isEnabledFor(logging.INFO), verbose
        monkeypatch.setenv("RL_LOGGING_LEVEL", "INFO")
        quiet_torchrl(False)
        assert log.isEnabledFor(logging.INFO)
        monkeypatch.delenv("RL_LOGGING_LEVEL")
        for verbose in (False, "__main__", ["hydra"]):
            log.setLevel(logging.INFO)
            quiet_torchrl(verbose)
            assert not log.isEnabledFor(logging.INFO) and log.isEnabledFor(logging.WARNING), verbose
    finally:
        log.setLevel(level)
