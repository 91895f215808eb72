"""A run split into two trainings with a resume selects and evaluates as the uninterrupted run.

The checkpoint holds the validation history and the kept policy (weights, target) that a longer run
goes on with: a validation the first training ran only because it ended there does not count. The
runs are the reliability tests' micro runs (episodes of 20 steps); one case runs in the fast tier,
every system on both backends and both validation schedules under ``-m slow``.
"""

from __future__ import annotations

import json

import pytest
import torch
from test_reliability import micro_cfg  # one micro config for the run-dir tests

from phev_marl.train.policy import checkpoint_path, read_checkpoint
from phev_marl.train.trainer import Trainer

SCHEDULES = {
    # Validations at 0, 2n, 4n: the split at n falls between two of them.
    "episodes": lambda n: {"trainer.eval_every": 2 * n},
    # Validations every 20 frames a vehicle (one episode): one falls on the split's last batch.
    "frames": lambda n: {"trainer.eval_every_frames": 20 * n},
}

FAST = ("multi", "batched", "episodes")
CASES = [pytest.param(system, backend, schedule,
                      marks=[] if (system, backend, schedule) == FAST else [pytest.mark.slow])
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


def test_a_split_that_leaves_episode_ends_unclosed_is_not_exact(tmp_path) -> None:
    """Two vehicles end their episodes together; a run of 1 episode closes one of them. Its checkpoint
    cannot continue bit for bit, and says so."""
    Trainer(_cfg("multi", "batched", "episodes", **{"trainer.episodes": 1}), tmp_path / "run").train()
    assert read_checkpoint(checkpoint_path(tmp_path / "run"))["exact_resume"] is False
    with pytest.warns(UserWarning, match="not bit for bit"):
        Trainer(_cfg("multi", "batched", "episodes", **{"trainer.episodes": 2, "trainer.resume": True}),
                tmp_path / "run")
