"""A run split into two trainings with a resume selects and evaluates as the uninterrupted run.

The checkpoint holds the validation history and the kept policy (weights, target) that a longer run
goes on with: a validation the first training ran only because it ended there does not count. It
also holds what the next step continues from (``resume_state``: the running episodes, the OU noise
and the rest of the collector's carrier, the batch whose episode ends it did not close yet), so a
split at any episode, in the middle of a batch and of the other vehicles' episodes, continues bit for
bit. The runs are the reliability tests' micro runs (episodes of 20 steps); one case of each test
runs in the fast tier (the split at any episode; the split at a multiple of the vehicles is its special
case), every system on both backends and both validation schedules under ``-m slow``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_reliability import micro_cfg  # one micro config for the run-dir tests

from phev_marl.train.integrity import with_integrity
from phev_marl.train.policy import checkpoint_path, read_checkpoint
from phev_marl.train.resume_state import RESUME_STATE_KEY
from phev_marl.train.trainer import Trainer, TrainerError

SCHEDULES = {
    # Validations at 0, 2n, 4n: the split at n falls between two of them.
    "episodes": lambda n: {"trainer.eval_every": 2 * n},
    # Validations every 20 frames a vehicle (one episode): one falls on the split's last batch.
    "frames": lambda n: {"trainer.eval_every_frames": 20 * n},
}

FAST = ("multi", "batched", "episodes")
# A split at a multiple of the vehicles, every case in the slow tier: the fast tier's split at any episode
# (test_a_split_at_any_episode_resumes_bit_for_bit) checks the same and more.
CASES = [pytest.param(system, backend, schedule, marks=[pytest.mark.slow])
         for system in ("multi", "single", "joint") for backend in ("batched", "pettingzoo") for schedule in SCHEDULES]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _cfg(system: str, backend: str, schedule: str, **over):
    n = 2 if backend == "batched" else 1
    return micro_cfg(system, backend, **{"trainer.eval_cycles": ["udds", "wltc"], **SCHEDULES[schedule](n), **over})


def _selection(trainer: Trainer, run) -> dict:
    metrics = json.loads((run / "metrics.json").read_text())
    best = trainer.best
    return {"validation_history": metrics["validation_history"], "best_episode": metrics["best_episode"],
            "best_ref_shift": metrics["best_ref_shift"], "best_validation": metrics["best_validation"],
            "eval": metrics["eval"], "eval_last": metrics["eval_last"], "best_score": best["score"]}


@pytest.mark.parametrize("system,backend,schedule", CASES)
def test_split_run_keeps_and_evaluates_the_uninterrupted_runs_policy(tmp_path, system, backend, schedule) -> None:
    n = 2 if backend == "batched" else 1
    whole = Trainer(_cfg(system, backend, schedule, **{"trainer.episodes": 4 * n}), tmp_path / "whole")
    whole.train()
    first = Trainer(_cfg(system, backend, schedule, **{"trainer.episodes": n}), tmp_path / "split")
    first.train()
    state = read_checkpoint(checkpoint_path(tmp_path / "split"))
    assert state["exact_resume"] is True
    # The first training is a whole run of n episodes: it validated at its end and keeps its own best.
    assert [v["episode"] for v in first.eval_history][-1] == n
    second = Trainer(_cfg(system, backend, schedule, **{"trainer.episodes": 4 * n, "trainer.resume": True}),
                     tmp_path / "split")
    second.train()
    a, b = _selection(whole, tmp_path / "whole"), _selection(second, tmp_path / "split")
    episodes = [v["episode"] for v in a["validation_history"]]
    assert episodes == ([0, 2 * n, 4 * n] if schedule == "episodes" else [0, n, 2 * n, 3 * n, 4 * n])
    assert a == b  # the same history, kept episode, target, scores and UDDS/WLTC results, to the last digit
    assert set(a["eval"]) == {"udds", "wltc"}
    wa, wb = whole.best["actor"], second.best["actor"]
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_finished_run_resumed_with_nothing_left_keeps_its_own_selection(tmp_path) -> None:
    """Resuming a run to the episodes it already has trains nothing and reports the run as it ended."""
    cfg = _cfg("multi", "batched", "episodes", **{"trainer.episodes": 2})
    first = Trainer(cfg, tmp_path / "run")
    first.train()
    again = Trainer(_cfg("multi", "batched", "episodes", **{"trainer.episodes": 2, "trainer.resume": True}),
                    tmp_path / "run")
    result = again.train()
    assert again.eval_history == first.eval_history
    assert result.best_episode == again.best["episode"] == first.best["episode"]
    assert [v["episode"] for v in again.eval_history] == [0, 2]


# -- a split at any episode ------------------------------------------------------------------------

# Episodes of 20 steps; the split falls between two validations of the episode schedule, inside a batch
# with episode ends after it and inside the running episodes. batched: 4 vehicles, batches of 15 steps;
# the four vehicles end episodes 5-8 together at step 9 of the third batch, and the split at 6 closes
# two of them (the vehicles are 5 steps into their next episodes at the end of the batch). pettingzoo:
# one vehicle, batches of 35 steps; episodes 2 and 3 end at steps 4 and 24 of the second batch, and the
# split at 2 closes the first (the vehicle is 10 steps into episode 4 at the end of the batch).
ANY_SPLIT = {"batched": {"env.num_envs": 4, "trainer.frames_per_batch": 60, "split": 6, "whole": 16, "eval": 8},
             "pettingzoo": {"env.num_envs": 1, "trainer.frames_per_batch": 35, "split": 2, "whole": 6, "eval": 4}}
ANY_SCHEDULES = {
    "episodes": lambda c: {"trainer.eval_every": c["eval"]},
    "frames": lambda c: {"trainer.eval_every_frames": 20 * c["env.num_envs"]},  # one a vehicle's episode
}


def _any_cfg(system: str, backend: str, schedule: str, **over):
    c = ANY_SPLIT[backend]
    fixed = {k: v for k, v in c.items() if "." in k}
    return micro_cfg(system, backend, **{"trainer.eval_cycles": ["udds", "wltc"], **fixed,
                                         **ANY_SCHEDULES[schedule](c), **over})


def _everything(trainer: Trainer, run) -> dict:
    """What the bar compares: selection, kept target, validation and test results, and each episode."""
    metrics = json.loads((run / "metrics.json").read_text())
    timing = ("frames_per_s", "wall_time_s")
    history = [{k: v for k, v in h.items() if k not in timing} for h in metrics["history"]]
    return {**_selection(trainer, run), "history": history, "frames": metrics["frames"],
            "updates": metrics["updates"], "episodes": metrics["episodes"]}


def _split_and_resume(tmp_path, system, backend, schedule, **over):
    c = ANY_SPLIT[backend]
    whole = Trainer(_any_cfg(system, backend, schedule, **{"trainer.episodes": c["whole"], **over}), tmp_path / "whole")
    whole.train()
    first = Trainer(_any_cfg(system, backend, schedule, **{"trainer.episodes": c["split"], **over}), tmp_path / "split")
    first.train()
    state = read_checkpoint(checkpoint_path(tmp_path / "split"))
    second = Trainer(_any_cfg(system, backend, schedule, **{"trainer.episodes": c["whole"], "trainer.resume": True,
                                                            **over}), tmp_path / "split")
    second.train()
    return whole, first, second, state


ANY_CASES = [pytest.param(system, backend, schedule,
                          marks=[] if (system, backend, schedule) == FAST else [pytest.mark.slow])
             for system in ("multi", "single", "joint") for backend in ("batched", "pettingzoo")
             for schedule in ANY_SCHEDULES]


@pytest.mark.parametrize("system,backend,schedule", ANY_CASES)
def test_a_split_at_any_episode_resumes_bit_for_bit(tmp_path, system, backend, schedule) -> None:
    whole, first, second, state = _split_and_resume(tmp_path, system, backend, schedule)
    c = ANY_SPLIT[backend]
    assert state["exact_resume"] is True and state["episode"] == c["split"]
    rs = state[RESUME_STATE_KEY]
    # The split falls inside a batch whose other episode ends are still open, and inside episodes.
    assert rs["open_batch"] is not None and rs["batch_ends_left"] > 0
    assert first.history[-1].frames < state["frames"]
    a, b = _everything(whole, tmp_path / "whole"), _everything(second, tmp_path / "split")
    assert a["episodes"] == b["episodes"] == c["whole"]
    assert a == b  # the same episodes, history, kept episode, target, scores and UDDS/WLTC results, to the last digit
    assert set(a["eval"]) == {"udds", "wltc"} and len(a["validation_history"]) >= 3
    wa, wb = whole.best["actor"], second.best["actor"]
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    la, lb = whole.learner.state_dict()["loss"], second.learner.state_dict()["loss"]
    assert all(torch.equal(la[k], lb[k]) for k in la)  # the last networks and targets too


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["batched", "pettingzoo"])
def test_a_split_at_any_episode_resumes_bit_for_bit_with_the_episode_schedule(tmp_path, backend) -> None:
    """Updates at each episode end (``trainer.update_schedule=episode``): the resumed run makes the
    updates of the ends the first one left open, in the same order."""
    over = {"trainer.update_schedule": "episode", "trainer.updates_per_frame": 0.25}
    whole, _, second, _ = _split_and_resume(tmp_path, "multi", backend, "episodes", **over)
    assert _everything(whole, tmp_path / "whole") == _everything(second, tmp_path / "split")


def test_a_split_twice_in_one_batch_resumes_bit_for_bit(tmp_path) -> None:
    """Split at 5 and again at 6 episodes (one end of the same group each), then run to the end."""
    c = ANY_SPLIT["batched"]
    cfg = lambda **o: _any_cfg("multi", "batched", "episodes", **o)  # noqa: E731
    whole = Trainer(cfg(**{"trainer.episodes": c["whole"]}), tmp_path / "whole")
    whole.train()
    Trainer(cfg(**{"trainer.episodes": 5}), tmp_path / "split").train()
    Trainer(cfg(**{"trainer.episodes": 6, "trainer.resume": True}), tmp_path / "split").train()
    last = Trainer(cfg(**{"trainer.episodes": c["whole"], "trainer.resume": True}), tmp_path / "split")
    last.train()
    assert _everything(whole, tmp_path / "whole") == _everything(last, tmp_path / "split")


def _as_earlier_version(run) -> None:
    """Rewrite the run's checkpoint as a phev-marl before ``resume_state`` wrote it: without the entry,
    exact only where every vehicle stands at the start of an episode with every end of its batch closed."""
    state = read_checkpoint(checkpoint_path(run))
    resume = state.pop(RESUME_STATE_KEY)
    state.pop("integrity")
    steps_driven = resume["env"]["core"]["ints"][:, 0]  # core_step.INT_COLUMNS: "k" first
    at_start = resume["batch_ends_left"] == 0 and bool((steps_driven == 0).all())
    state["exact_resume"] = bool(state["exact_resume"] and at_start)
    torch.save(with_integrity(state), checkpoint_path(run))


def test_a_checkpoint_of_an_earlier_version_mid_episode_resumes_with_the_warning(tmp_path) -> None:
    """Without ``resume_state`` the running episodes restart: the run goes on, not bit for bit, and says so."""
    cfg = lambda **o: _any_cfg("multi", "batched", "episodes", **o)  # noqa: E731
    Trainer(cfg(**{"trainer.episodes": 6}), tmp_path / "run").train()
    _as_earlier_version(tmp_path / "run")
    assert read_checkpoint(checkpoint_path(tmp_path / "run"))["exact_resume"] is False
    with pytest.warns(UserWarning, match="not bit for bit"):
        resumed = Trainer(cfg(**{"trainer.episodes": 8, "trainer.resume": True}), tmp_path / "run")
    result = resumed.train()
    assert result.episodes == 8 and [h.episode for h in resumed.history] == list(range(1, 9))
    # The restarted episodes are whole episodes of 20 steps.
    assert [h.steps for h in resumed.history[6:]] == [20, 20]


def test_a_checkpoint_of_an_earlier_version_at_episode_starts_still_resumes_bit_for_bit(tmp_path) -> None:
    """An earlier version's exact checkpoint (every vehicle at an episode start) replays that reset."""
    cfg = lambda **o: _cfg("multi", "batched", "episodes", **o)  # noqa: E731
    whole = Trainer(cfg(**{"trainer.episodes": 8}), tmp_path / "whole")
    whole.train()
    Trainer(cfg(**{"trainer.episodes": 2}), tmp_path / "split").train()
    _as_earlier_version(tmp_path / "split")
    assert read_checkpoint(checkpoint_path(tmp_path / "split"))["exact_resume"] is True
    second = Trainer(cfg(**{"trainer.episodes": 8, "trainer.resume": True}), tmp_path / "split")
    second.train()
    assert _everything(whole, tmp_path / "whole") == _everything(second, tmp_path / "split")


def test_a_damaged_resume_state_is_refused_before_anything_is_written(tmp_path) -> None:
    cfg = lambda **o: _any_cfg("multi", "batched", "episodes", **o)  # noqa: E731
    run = tmp_path / "run"
    Trainer(cfg(**{"trainer.episodes": 6}), run).train()
    state = read_checkpoint(checkpoint_path(run))
    state.pop("integrity")
    state[RESUME_STATE_KEY]["env"]["core"]["ints"] = state[RESUME_STATE_KEY]["env"]["core"]["ints"][:2]
    torch.save(with_integrity(state), checkpoint_path(run))
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    with pytest.raises(TrainerError, match=r"cannot resume: .*'ints'.*expected int64 \(4, 6\)"):
        Trainer(cfg(**{"trainer.episodes": 8, "trainer.resume": True}), run)
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == before


# -- the env's episode state ------------------------------------------------------------------------


def _pettingzoo(seed):
    from phev_marl.envs import multimode_phev_v0

    env = multimode_phev_v0.parallel_env()
    env.reset(seed=seed)

    def step(u):
        if not env.agents:
            env.reset()
        obs, rew, _, trunc, info = env.step({"mg1": u[:1].astype(np.float32), "mg2": u[1:2].astype(np.float32)})
        return [obs["mg1"].tolist(), obs["mg2"].tolist(), rew, trunc, info]

    return env, step


def _gymnasium(seed):
    import gymnasium

    env = gymnasium.make("phev_marl/MultiModePHEV-Joint-v0").unwrapped
    env.reset(seed=seed)

    def step(u):
        obs, rew, term, trunc, info = env.step(u.astype(np.float32))
        if term or trunc:
            env.reset()
        return [obs.tolist(), rew, trunc, info]

    return env, step


def _torchrl(seed):
    from phev_marl.envs import make_torchrl_env

    env = make_torchrl_env("multi", num_envs=3, seed=seed)
    carry = {"td": env.reset()}

    def step(u):
        td = carry["td"]
        td.set(("agents", "action"), torch.from_numpy(u.reshape(3, 2, 1).astype(np.float32)))
        td, carry["td"] = env.step_and_maybe_reset(td)
        nxt = td["next"]
        return [nxt["agents", "observation"].tolist(), nxt["agents", "reward"].tolist(), nxt["done"].tolist(),
                {k: v.tolist() for k, v in nxt["agents", "info"].items()}]

    return env, step


@pytest.mark.parametrize("make,width", [(_pettingzoo, 2), (_gymnasium, 2), (_torchrl, 6)],
                         ids=["pettingzoo", "gymnasium", "torchrl"])
def test_an_env_continues_its_episodes_from_its_episode_state(make, width) -> None:
    """Another env of the same options, seeded otherwise, continues bit for bit from the saved state:
    the rest of the episode, the reset at its end (the learning cycle's phase order drawn from the
    saved generator, built in the new env on its first use) and the next episode."""
    rng = np.random.default_rng(0)
    a, step_a = make(0)
    for _ in range(700):
        step_a(rng.uniform(-1, 1, width))
    state = a.episode_state()
    assert state["core"]["ints"][:, 0].min() > 0  # inside an episode
    b, step_b = make(12345)
    b.load_episode_state(state)
    n_resets = 0
    for _ in range(1200):  # the learning cycle has 1128 steps: one reset at least
        u = rng.uniform(-1, 1, width)
        before = int(a.core.k.sum())
        assert step_a(u) == step_b(u)
        n_resets += int(a.core.k.sum()) < before
    assert n_resets >= 1


def test_a_core_refuses_the_state_of_another_env() -> None:
    from phev_marl.envs.core import BatchedCore

    three = BatchedCore(3)
    three.reset(np.arange(3), [np.random.default_rng(i) for i in range(3)])
    with pytest.raises(ValueError, match=r"env state entry 'fs': expected float64 \(2, \d+\) .* got float64 \(3, "):
        BatchedCore(2).load_state_dict(three.state_dict())
    state = three.state_dict()
    del state["kernel_out"]
    with pytest.raises(ValueError, match=r"'kernel_out': expected .* got nothing"):
        BatchedCore(3).load_state_dict(state)


def test_a_resume_without_the_saved_buffer_continues_the_episodes_and_says_it_is_not_exact(tmp_path) -> None:
    cfg = lambda **o: _any_cfg("multi", "batched", "episodes", **{"trainer.save_replay_buffer": False, **o})  # noqa: E731
    Trainer(cfg(**{"trainer.episodes": 6}), tmp_path / "run").train()
    assert read_checkpoint(checkpoint_path(tmp_path / "run"))["exact_resume"] is False
    with pytest.warns(UserWarning, match=r"continues its episodes with an empty buffer, but not bit for bit"):
        resumed = Trainer(cfg(**{"trainer.episodes": 8, "trainer.resume": True}), tmp_path / "run")
    resumed.train()
    # The open batch's two other ends close where they were: episodes 7 and 8 keep their 20 steps and frames.
    assert [(h.episode, h.steps, h.frames) for h in resumed.history[6:]] == [(7, 20, 160), (8, 20, 160)]
