"""The end-of-run baseline rows (phev_marl.train.baselines): the worker process gives exactly the
in-process rows, and a stopped worker gives none."""

from __future__ import annotations

import math

from phev_marl.train.baselines import BaselineWorker, baseline_rows
from phev_marl.train.policy import SUMMARY_KEYS


def test_worker_gives_the_in_process_rows_and_gaps() -> None:
    worker = BaselineWorker(["udds"], 0.28, "immd_phev", SUMMARY_KEYS)
    here = baseline_rows(["udds"], 0.28, "immd_phev", SUMMARY_KEYS)
    there = worker.result()
    assert worker.error is None and there == here  # bit for bit: the same deterministic computation
    rows, gaps = there
    assert set(rows) == {"rule-based", "DP optimum"} and set(rows["rule-based"]["udds"]) == set(SUMMARY_KEYS)
    assert math.isfinite(gaps["udds"]) and gaps["udds"] > 0  # rule-based lies above DP at its own end SoC
    assert rows["DP optimum"]["udds"]["fuel_total_l_per_100km"] < rows["rule-based"]["udds"]["fuel_total_l_per_100km"]


def test_a_stopped_worker_gives_no_rows_and_a_failing_one_says_why() -> None:
    worker = BaselineWorker(["udds"], 0.28, "immd_phev", SUMMARY_KEYS)
    worker.stop()
    assert worker.result() is None
    bad = BaselineWorker(["no_such_cycle"], 0.28, "immd_phev", SUMMARY_KEYS)
    assert bad.result() is None and "no_such_cycle" in bad.error


def test_inside_a_joblib_worker_no_process_is_started(monkeypatch) -> None:
    """Under loky's start method (Hydra's joblib launcher) a spawned child cannot set itself up: the worker
    starts nothing and says why, and the caller computes the rows in process."""
    import multiprocessing

    monkeypatch.setattr(multiprocessing, "get_start_method", lambda allow_none=False: "loky")
    worker = BaselineWorker(["udds"], 0.28, "immd_phev", SUMMARY_KEYS)
    assert worker._proc is None and worker.result() is None and "'loky'" in worker.error
