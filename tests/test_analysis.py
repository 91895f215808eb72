"""Sweep aggregation, convergence episode, sensitivity level, statistics and the report command.

Fast tests build a synthetic multirun directory (``multirun.yaml``, run directories, TensorBoard
events written with ``torch.utils.tensorboard.SummaryWriter``); the slow test runs a real
``phev-marl train -m trainer=smoke ...`` multirun once per session, with one job made to fail.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from phev_marl.analysis.cli import build_report, report_main
from phev_marl.train.convergence import convergence_episode, moving_average
from phev_marl.analysis.figures import mean_band, plot_agent_curves
from phev_marl.analysis.sensitivity import (
    group_sensitivity,
    paper_implied_ratio,
    project_1d,
    sensitivity_level,
    table6_markdown,
)
from phev_marl.analysis.stats import mean_ci, t_quantile, verdict_best, verdict_compare, welch_diff_ci
from phev_marl.analysis.sweep import expected_jobs, read_curves, read_sweep, write_job_table

REPO = Path(__file__).resolve().parents[1]


# -- a synthetic multirun -----------------------------------------------------------------------------


def _config(relevance: float, seed: int, depth: int = 3, episodes: int = 10) -> dict:
    return {
        "env": {"cycle": "learning", "initial_soc": 0.28, "relevance_ratio": relevance},
        "vehicle": {"name": "immd_phev"},
        "agent": {"system": "multi", "critic_depth": depth, "actor_lr": 1e-4, "critic_lr": 1e-3,
                  "noise": {"theta": 1e-4, "sigma": 0.2, "dt": 0.05}},
        "trainer": {"episodes": episodes, "convergence_window": 3, "convergence_band": 0.05,
                    "eval_cycles": ["udds", "wltc"]},
        "logger": {"backend": "tensorboard", "log_dir": "tb"},
        "seed": seed,
        "run_name": "relevance_ratio",
    }


def _curves(relevance: float, seed: int, n: int) -> dict[str, np.ndarray]:
    ep = np.arange(1, n + 1, dtype=float)
    base = -100.0 * np.exp(-ep / 2.0) - 10.0 - 5.0 * relevance
    return {"mg1": base + 0.1 * seed, "mg2": 2.0 * base - 0.2 * seed}


def _write_events(run_dir: Path, curves: dict[str, np.ndarray]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    w = SummaryWriter(log_dir=str(run_dir / "tb"))
    for i in range(len(next(iter(curves.values())))):
        for agent, c in curves.items():
            w.add_scalar(f"train/reward/{agent}", float(c[i]), i + 1)
        w.add_scalar("train/reward/total", float(sum(c[i] for c in curves.values())), i + 1)
    w.close()


def _write_job(sweep: Path, num: int, overrides: list[str], cfg: dict, *, metrics: dict | None,
               curves: dict[str, np.ndarray] | None) -> Path:
    d = sweep / str(num)
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (d / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"num": num}}}))
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    if metrics is not None:
        (d / "metrics.json").write_text(json.dumps(metrics))
    if curves is not None:
        _write_events(d, curves)
    return d


def _metrics(episodes: int, relevance: float, seed: int) -> dict:
    fuel = 4.5 + relevance + 0.01 * seed
    ev = {c: {"fuel_l_per_100km": fuel + k, "fuel_corrected_l_per_100km": fuel - 0.1 + k,
              "fuel_total_l_per_100km": fuel + 0.2 + k, "fuel_total_corrected_l_per_100km": fuel + 0.1 + k,
              "soc_end": 0.29, "soc_error_pct": 3.5} for k, c in enumerate(("udds", "wltc"))}
    return {"episodes": episodes, "computation_time_s": 10.0 + seed, "convergence_episode": 5, "eval": ev,
            "gap_to_dp_same_soc_pct": {"udds": 10.0 * relevance + seed, "wltc": 5.0 + seed}}


@pytest.fixture()
def synthetic_sweep(tmp_path: Path) -> Path:
    """6 expected jobs (R_rel 0/0.2 x seeds 0,1,2): 3 ok, 1 failed, 1 unfinished, 1 missing."""
    sweep = tmp_path / "multirun"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {
        "sweeper": {"params": {"seed": "0"}},
        "overrides": {"task": ["trainer=smoke", "env.relevance_ratio=0.0,0.2", "seed=0,1,2"]}}}))
    jobs = expected_jobs(sweep / "multirun.yaml")
    n = 10
    for num, ovs in enumerate(jobs):
        kv = dict(o.split("=", 1) for o in ovs)
        r, seed = float(kv["env.relevance_ratio"]), int(kv["seed"])
        cfg = _config(r, seed, episodes=n)
        if num == 4:
            continue  # missing: never got a run directory
        if num == 3:
            _write_job(sweep, num, ovs, cfg, metrics=None, curves=None)  # raised before its first evaluation
        elif num == 5:
            _write_job(sweep, num, ovs, cfg, metrics=_metrics(4, r, seed),
                       curves={a: c[:4] for a, c in _curves(r, seed, n).items()})
        else:
            _write_job(sweep, num, ovs, cfg, metrics=_metrics(n, r, seed), curves=_curves(r, seed, n))
    return sweep


def _digest(root: Path) -> dict[str, tuple[str, int]]:
    return {p.relative_to(root).as_posix(): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


# -- sweep aggregation ----------------------------------------------------------------------------------


def test_expected_jobs_follow_hydra_order(synthetic_sweep: Path) -> None:
    jobs = expected_jobs(synthetic_sweep / "multirun.yaml")
    assert len(jobs) == 6
    # the command line replaces the preset's seed axis in place; the sweep is a cartesian product
    assert jobs[0] == ["seed=0", "trainer=smoke", "env.relevance_ratio=0.0"]
    assert jobs[4] == ["seed=2", "trainer=smoke", "env.relevance_ratio=0.0"]


def test_read_sweep_statuses_and_rows(synthetic_sweep: Path) -> None:
    sweep = read_sweep(synthetic_sweep)
    assert [j.status for j in sweep.jobs] == ["ok", "ok", "ok", "failed", "missing", "unfinished"]
    assert sweep.swept_keys == ("env.relevance_ratio",)
    assert sweep.agents == ("mg1", "mg2")
    assert sweep.eval_cycles == ("udds", "wltc")
    ok = sweep.jobs[0]
    expected = _curves(0.0, 0, 10)
    assert ok.curve_source == "tensorboard"
    np.testing.assert_allclose(ok.curves["mg1"], expected["mg1"], rtol=1e-6)
    np.testing.assert_allclose(ok.total_curve, expected["mg1"] + expected["mg2"], rtol=1e-6)
    assert ok.seed == 0 and ok.setting == "env.relevance_ratio=0.0"
    assert ok.ce == convergence_episode(expected["mg1"] + expected["mg2"], 3, 0.05).episode
    mean, std = ok.reward_stats()["mg2"]
    assert mean == pytest.approx(expected["mg2"].mean(), rel=1e-6)
    assert std == pytest.approx(expected["mg2"][2:].std(), rel=1e-5)  # episodes 3..10 of 10
    assert "raised" in sweep.jobs[3].reason and "no run directory" in sweep.jobs[4].reason
    assert "4/10 episodes" in sweep.jobs[5].reason
    assert math.isnan(sweep.jobs[5].indicator("fe", "udds"))  # unfinished jobs do not count


def test_failed_job_is_listed_and_the_others_still_count(synthetic_sweep: Path, tmp_path: Path) -> None:
    sweep = read_sweep(synthetic_sweep)
    files = write_job_table(sweep, tmp_path / "out")
    csv_text = files[0].read_text()
    lines = csv_text.strip().splitlines()
    assert len(lines) == 1 + 6
    assert ",failed," in lines[4] and ",missing," in lines[5] and ",unfinished," in lines[6]
    md = files[1].read_text()
    assert "3 ok, 1 unfinished, 1 failed, 0 rejected, 1 missing" in md
    assert "## Jobs left out of the statistics" in md
    settings = sweep.settings()
    assert [j.ok for j in settings["env.relevance_ratio=0.2"]] == [True, False, False]
    assert mean_ci([j.indicator("fe", "udds") for j in settings["env.relevance_ratio=0.0"]]).n == 2


def test_report_fuel_includes_engine_starts_as_compare_and_the_trainer(synthetic_sweep: Path) -> None:
    """FE in every report table is the fuel with the engine starts' fuel (``fuel_total_*``), the number the
    train table, HParams and ``compare`` show, not the map's fuel alone."""
    from phev_marl.analysis.sweep import job_rows
    from phev_marl.sim.metrics import REPORTED_FUEL
    from phev_marl.train.logging import summary_table

    sweep = read_sweep(synthetic_sweep)
    job = sweep.jobs[0]
    m = job.eval["udds"]
    assert job.indicator("fe", "udds") == m["fuel_total_corrected_l_per_100km"] != m["fuel_corrected_l_per_100km"]
    assert job.indicator("fe_raw", "udds") == m["fuel_total_l_per_100km"]
    cols, rows = job_rows(sweep)
    row = dict(zip(cols, rows[0]))
    assert row["fe_corr_udds_l_per_100km"] == m["fuel_total_corrected_l_per_100km"]
    assert row["fe_udds_l_per_100km"] == m["fuel_total_l_per_100km"]
    # the trainer's end-of-run table prints the same two numbers
    line = summary_table({"learned": {"udds": m}}).splitlines()[1].split()
    assert [float(x) for x in line[2:4]] == pytest.approx([m["fuel_total_l_per_100km"],
                                                          m["fuel_total_corrected_l_per_100km"]], abs=5e-4)
    assert REPORTED_FUEL["fuel_corrected_l_per_100km"] == "fuel_total_corrected_l_per_100km"


def test_report_is_idempotent(synthetic_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    first = build_report([synthetic_sweep], out)
    before = _digest(out)
    assert {"jobs.csv", "jobs.md", "settings.csv", "settings.md", "table7_rewards.md", "report.md",
            "agent_curves.png", "rewards_by_setting.png", "indicators.png", "fig11_agent_curves.png"} <= set(before)
    # the same-SoC gap to DP and the SoC error per setting, and a verdict on the gap
    header = (out / "settings.csv").read_text().splitlines()[0].split(",")
    assert {"gap_dp_same_soc_udds", "gap_dp_same_soc_wltc", "soc_error_udds"} <= set(header)
    md = (out / "settings.md").read_text()
    assert "same-SoC gap to DP on udds" in md and "gap to DP udds [%]" in (out / "soc_fuel.md").read_text()
    second = build_report([synthetic_sweep], out)
    assert _digest(out) == before  # same bytes, files not even rewritten
    assert first.files == second.files


def test_report_main_writes_into_the_sweep_and_prints_failures(synthetic_sweep: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert report_main([f"sweep_dir={synthetic_sweep}", "figures=false"]) == 0
    out = capsys.readouterr().out
    assert "#3 failed" in out and "#4 missing" in out and "#5 unfinished" in out
    assert (synthetic_sweep / "report" / "jobs.md").is_file()
    # the report folder inside the sweep is not mistaken for a job on the next run
    assert len(read_sweep(synthetic_sweep).jobs) == 6


@pytest.mark.parametrize(("argv", "match"), [
    (["out=x"], "sweep_dir is required"),
    (["sweep_dir"], "is not key=value"),
    (["sweep_dir=a", "colour=red"], "unknown key 'colour'"),
    (["sweep_dir=/nonexistent/sweep"], "is not a directory"),
    (["sweep_dir=.", "level=1.5"], r"level must be < 1, got 1.5"),
    (["sweep_dir=.", "figures=maybe"], "figures must be true or false"),
])
def test_report_main_rejects_bad_arguments(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert report_main(argv) == 2
    import re

    assert re.search(match, capsys.readouterr().err)


def test_read_sweep_rejects_a_folder_without_jobs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="neither multirun.yaml nor any run directory"):
        read_sweep(tmp_path)
    with pytest.raises(ValueError, match="is not a directory"):
        read_sweep(tmp_path / "nope")


def test_read_curves_keeps_the_latest_value_of_a_repeated_step(tmp_path: Path) -> None:
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "run"
    w = SummaryWriter(log_dir=str(run / "tb"))
    for step, v in [(1, -5.0), (2, -4.0), (3, -99.0)]:
        w.add_scalar("train/reward/mg1", v, step, walltime=100.0 + step)
    w.close()
    w = SummaryWriter(log_dir=str(run / "tb"), filename_suffix=".resumed")  # a resumed run logs step 3 again
    w.add_scalar("train/reward/mg1", -3.0, 3, walltime=200.0)
    w.close()
    assert read_curves(run)["mg1"].tolist() == [-5.0, -4.0, -3.0]


def test_config_drift_within_a_setting_is_flagged(synthetic_sweep: Path) -> None:
    # conf/ changed while the sweep ran: job 2 (R_rel 0.0, seed 2) got another OU dt
    cfg_file = synthetic_sweep / "2" / "config.yaml"
    cfg = yaml.safe_load(cfg_file.read_text())
    cfg["agent"]["noise"]["dt"] = 0.01
    cfg_file.write_text(yaml.safe_dump(cfg))
    sweep = read_sweep(synthetic_sweep)
    assert sweep.drift_keys() == ("agent.noise.dt",)
    assert sweep.varied_params() == ("env.relevance_ratio",)  # drift is not a study parameter
    assert "config drift" in sweep.drift_note() and "0.01 in jobs 2" in sweep.drift_note()


def test_metrics_history_is_the_fallback_without_tensorboard(tmp_path: Path) -> None:
    sweep = tmp_path / "s"
    cfg = _config(0.2, 0, episodes=3)
    cfg["logger"]["backend"] = "none"
    m = _metrics(3, 0.2, 0)
    m["history"] = [{"episode": i + 1, "reward": {"mg1": -1.0 * i, "mg2": -2.0 * i}} for i in range(3)]
    _write_job(sweep, 0, ["seed=0"], cfg, metrics=m, curves=None)
    job = read_sweep(sweep).jobs[0]
    assert job.curve_source == "metrics.json" and job.curves["mg2"].tolist() == [0.0, -2.0, -4.0]


# -- convergence episode ------------------------------------------------------------------------------


def test_convergence_episode_of_a_constructed_curve() -> None:
    # rises, then settles at -10 from episode 6 on; window 3 -> moving averages end at episodes 3..14
    curve = [-100, -80, -60, -40, -20, -10, -10, -10, -10, -10, -10, -10, -10, -10]
    c = convergence_episode(curve, window=3, band=0.05)
    # m_7 = (-20-10-10)/3 = -13.3 is outside the 0.5 band around -10, m_8 = -10 is inside: CE = 8
    assert c.episode == 8 and c.final_value == pytest.approx(-10.0) and c.band_abs == pytest.approx(0.5)
    # a wider band admits m_7 (|-13.3 + 10| = 3.3 <= 0.5 * 10) but not m_6 = -23.3
    assert convergence_episode(curve, window=3, band=0.5).episode == 7


def test_convergence_needs_a_full_window_in_the_band() -> None:
    assert convergence_episode([-8.0, -6.0, -4.0, -2.0, -1.0], window=2, band=0.05).episode is None
    assert convergence_episode([-1.0, -1.0], window=3).episode is None  # shorter than the window
    # a late spike restarts the count: the last window must be preceded by a stable run
    spike = [-10.0] * 8 + [-30.0] + [-10.0] * 2
    assert convergence_episode(spike, window=2, band=0.05).episode is None
    assert convergence_episode(spike + [-10.0] * 3, window=2, band=0.05).episode == 11


def test_moving_average_and_bad_inputs() -> None:
    np.testing.assert_allclose(moving_average([1.0, 2.0, 3.0, 4.0], 2), [1.5, 2.5, 3.5])
    with pytest.raises(ValueError, match="window must be an integer >= 1"):
        moving_average([1.0], 0)
    with pytest.raises(ValueError, match="band must be a finite fraction > 0"):
        convergence_episode([1.0, 2.0], window=1, band=0.0)
    with pytest.raises(ValueError, match="non-finite reward at episode 2"):
        convergence_episode([1.0, float("nan"), 2.0], window=1)
    with pytest.raises(ValueError, match="must be 1-D"):
        convergence_episode(np.zeros((2, 3)), window=1)


# -- sensitivity level ----------------------------------------------------------------------------------


def test_sensitivity_level_hand_computed() -> None:
    # critic depth 2, 3, 4 -> standardised, PC1 = the column itself, mapped to x = 1, 1.5, 2
    p = project_1d([[2.0], [3.0], [4.0]], ["agent.critic_depth"])
    np.testing.assert_allclose(p.x, [1.0, 1.5, 2.0])
    # CT: best depth 3 (8 s), worst depth 4 (12 s): |8 - 12| * 1.5 / (8 * |1.5 - 2|) = 1.5 -> 150 %
    assert sensitivity_level(8.0, 12.0, p.x[1], p.x[2]) == pytest.approx(150.0)
    # eq. 27 on vectors: ||(3, 4)|| = 5, ||(3, 4) - (0, 0)|| = 5: L_s = |dy| / y_best
    assert sensitivity_level(20.0, 33.0, [3.0, 4.0], [0.0, 0.0]) == pytest.approx(65.0)
    assert math.isnan(sensitivity_level(0.0, 1.0, 1.0, 2.0))
    # learning-rate Groups 2.3 (1e-4/1e-3) and 2.4 (1e-3/1e-4) share one PC1 value: L_s is unbounded
    x = project_1d([[1e-4, 1e-4], [1e-3, 1e-3], [1e-4, 1e-3], [1e-3, 1e-4], [1e-5, 1e-5]], ["a", "c"]).x
    assert x[2] == pytest.approx(x[3]) and sensitivity_level(4.589, 4.726, x[2], x[3]) == math.inf
    with pytest.raises(ValueError, match="same shape"):
        sensitivity_level(1.0, 2.0, [1.0, 2.0], [1.0])


def test_projection_logs_wide_parameters_and_fixes_the_sign() -> None:
    # equal actor/critic learning rates 1e-4, 1e-3, 1e-2: log10 -> -4, -3, -2 on both columns
    p = project_1d([[1e-4, 1e-4], [1e-3, 1e-3], [1e-2, 1e-2]], ["agent.actor_lr", "agent.critic_lr"])
    assert p.transforms == ("log10", "log10")
    np.testing.assert_allclose(p.direction, [2 ** -0.5, 2 ** -0.5])
    np.testing.assert_allclose(p.x, [1.0, 1.5, 2.0])
    assert p.explained == pytest.approx(1.0)
    # Table 4 (theta, sigma): theta spans 10x -> log10; sigma 0.2..0.5 stays linear
    q = project_1d([[1e-4, 0.2], [1e-4, 0.5], [1e-3, 0.2]], ["agent.noise.theta", "agent.noise.sigma"])
    assert q.transforms == ("log10", "linear")
    np.testing.assert_allclose(q.x, [1.5, 1.0, 2.0])
    with pytest.raises(ValueError, match="at least 2 settings"):
        project_1d([[1.0]], ["a"])
    with pytest.raises(ValueError, match="are identical"):
        project_1d([[1.0], [1.0]], ["a"])
    with pytest.raises(ValueError, match="one column per key"):
        project_1d([[1.0, 2.0]], ["a"])


def test_group_sensitivity_on_a_depth_sweep(tmp_path: Path) -> None:
    sweep_dir = tmp_path / "critic_depth"
    ct = {2: [10.0, 10.5], 3: [8.0, 8.5], 4: [12.0, 12.5]}  # per seed
    num = 0
    for depth, times in ct.items():
        for seed, t in enumerate(times):
            cfg = _config(0.2, seed, depth=depth, episodes=10)
            cfg["run_name"] = "critic_depth"
            m = _metrics(10, 0.2, seed)
            m["computation_time_s"] = t
            _write_job(sweep_dir, num, [f"agent.critic_depth={depth}", f"seed={seed}"], cfg, metrics=m,
                       curves=_curves(0.2, seed, 10))
            num += 1
    sweep = read_sweep(sweep_dir)
    assert sweep.varied_params() == ("agent.critic_depth",)
    g = group_sensitivity(sweep)
    r = g.indicators["ct"]
    assert (r.best, r.worst) == ("agent.critic_depth=3", "agent.critic_depth=4")
    # means 8.25 and 12.25, x = 1.5 and 2: 4 * 1.5 / (8.25 * 0.5) = 145.45 %
    assert r.ls_pct == pytest.approx(4.0 * 1.5 / (8.25 * 0.5) * 100.0)
    # per seed: 4 * 1.5 / (8 * 0.5) = 150 %, 4 * 1.5 / (8.5 * 0.5) = 141.18 %
    assert r.ls_per_seed.mean == pytest.approx((150.0 + 400.0 * 1.5 / 4.25) / 2.0)
    assert r.settled
    text = table6_markdown([g])
    assert "Networks layers (Group1)" in text and "7.9" in text  # the paper's CT L_s beside ours


def test_paper_implied_projection_ratio() -> None:
    # L_s / (|dy| / y_best): the paper's learning-rate FE row implies ||x_b|| / ||x_b - x_w|| = 1.571
    assert paper_implied_ratio("learning_rate", "fe") == pytest.approx(6.186 / (0.179 / 4.547 * 100.0))
    assert math.isnan(paper_implied_ratio("ou_noise", "ct"))


# -- statistics ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("df", "q"), [(1, 12.7062), (2, 4.3027), (4, 2.7764), (9, 2.2622), (1000, 1.9623)])
def test_t_quantile_matches_tables(df: int, q: float) -> None:
    assert t_quantile(0.975, df) == pytest.approx(q, abs=1e-4)


def test_mean_ci_and_welch() -> None:
    ci = mean_ci([1.0, 2.0, 3.0, float("nan")])  # the failed job's NaN is dropped
    assert ci.n == 3 and ci.mean == 2.0 and ci.half_width == pytest.approx(4.3027 / math.sqrt(3), abs=1e-4)
    assert math.isnan(mean_ci([5.0]).low)
    d = welch_diff_ci([3.0, 3.1, 2.9], [1.0, 1.1, 0.9])
    assert d.excludes_zero and d.diff == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"confidence level must be < 1, got 95"):
        mean_ci([1.0, 2.0], level=95)
    with pytest.raises(ValueError, match="degrees of freedom must be > 0"):
        t_quantile(0.975, 0)


def test_verdicts_claim_only_what_the_intervals_support() -> None:
    clear = verdict_best({"0.0": [-10.0, -10.2, -9.8], "0.2": [-5.0, -5.1, -4.9], "0.4": [-20.0, -21.0, -19.0]},
                         higher_is_better=True, what="reward")
    assert clear.settled and clear.leader == "0.2" and "0.2 is best on reward" in clear.text
    overlap = verdict_best({"0.0": [-5.0, -6.0, -4.0], "0.2": [-4.9, -6.1, -3.8]}, higher_is_better=True,
                           what="reward")
    assert not overlap.settled and "do not settle" in overlap.text and overlap.leader == "0.2"
    one_seed = verdict_best({"a": [1.0], "b": [2.0]}, higher_is_better=False)
    assert not one_seed.settled and "only 1 seed" in one_seed.text
    no_data = verdict_best({"a": [1.0, 1.1, 0.9], "b": [float("nan")]}, higher_is_better=False)
    assert not no_data.settled and "no data for b" in no_data.text
    same = verdict_best({"a": [12.0, 12.0], "b": [12.0, 12.0]}, higher_is_better=False, what="CE")
    assert not same.settled and "same CE" in same.text
    with pytest.raises(ValueError, match="groups is empty"):
        verdict_best({}, higher_is_better=True)
    win = verdict_compare([4.40, 4.41, 4.39], [4.50, 4.52, 4.51], name_a="multi-agent", name_b="single-agent",
                          higher_is_better=False, what="fuel")
    assert win.settled and win.leader == "multi-agent"
    tie = verdict_compare([4.4, 4.6, 4.5], [4.5, 4.4, 4.6], name_a="multi-agent", name_b="single-agent",
                          higher_is_better=False, what="fuel")
    assert not tie.settled and "do not settle" in tie.text


# -- figures --------------------------------------------------------------------------------------------


def test_figures_are_pngs(synthetic_sweep: Path, tmp_path: Path) -> None:
    from phev_marl.analysis.figures import plot_indicators, plot_sensitivity, plot_soc_traces
    from phev_marl.analysis.sensitivity import PAPER_TABLE6

    png = b"\x89PNG\r\n\x1a\n"
    sweep = read_sweep(synthetic_sweep)
    p = plot_agent_curves(sweep, tmp_path / "f.png")
    assert p is not None and p.read_bytes()[:8] == png
    assert plot_indicators(sweep, tmp_path / "i.png").read_bytes()[:8] == png  # with the gap panel
    g = group_sensitivity(sweep, params=["env.relevance_ratio"])
    assert plot_sensitivity([g], tmp_path / "t6.png", PAPER_TABLE6).read_bytes()[:8] == png
    assert plot_sensitivity([], tmp_path / "none.png") is None
    t = np.arange(1.0, 4.0)
    assert plot_soc_traces({"best": (t, t * 0.1), "DP optimum": (t, t * 0.1)}, tmp_path / "s.png",
                           "x").read_bytes()[:8] == png
    m, lo, hi = mean_band([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    assert m.tolist() == [2.0, 3.0] and (lo < m).all() and (hi > m).all()


def test_analysis_does_not_import_torch() -> None:
    code = ("import sys, phev_marl.analysis.cli, phev_marl.analysis.sensitivity, phev_marl.analysis.figures; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=REPO)


# -- a real multirun ------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def real_multirun(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``trainer=smoke`` x R_rel 0, 0.2 x (shipped vehicle, a broken TOML): 2 jobs train, 2 fail."""
    root = tmp_path_factory.mktemp("real_multirun")
    bad = root / "broken_vehicle.toml"
    bad.write_text("not = [valid toml\n")
    sweep = root / "sweep"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "phev_marl.cli", "train", "-m", "trainer=smoke", "env.relevance_ratio=0,0.2",
         f"vehicle.name=immd_phev,{bad}", f"hydra.sweep.dir={sweep}"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode != 0, "the broken vehicle should make the multirun report a failure"
    assert (sweep / "multirun.yaml").is_file(), proc.stderr[-2000:]
    return sweep


@pytest.mark.slow
def test_real_multirun_aggregates_and_marks_the_failure(real_multirun: Path, tmp_path: Path) -> None:
    sweep = read_sweep(real_multirun)
    assert len(sweep.jobs) == 4
    # the broken vehicle is caught by the config check: rejected before any work, no run directory
    assert [j.status for j in sweep.jobs] == ["ok", "rejected", "ok", "rejected"]
    assert all("broken_vehicle.toml" in j.reason for j in sweep.jobs if j.status == "rejected")
    assert sweep.swept_keys == ("env.relevance_ratio", "vehicle.name")
    for job in sweep.ok_jobs:
        metrics = json.loads((real_multirun / job.path / "metrics.json").read_text())
        assert job.curve_source == "tensorboard" and job.episodes == metrics["episodes"]
        # The TensorBoard curves are the trainer's per-episode rewards, one point per group of episodes
        # that ended at the same step (the batched backend's vehicles: their mean, Trainer._log_episode).
        groups: dict[int, list[dict]] = {}
        for h in metrics["history"]:
            groups.setdefault(h["frames"], []).append(h)
        assert len(groups) < len(metrics["history"])  # smoke: 3 episodes of the 64 vehicles end together
        for agent in ("mg1", "mg2"):
            np.testing.assert_allclose(job.curves[agent], [np.mean([h["reward"][agent] for h in g])
                                                           for g in groups.values()], rtol=1e-6)
        assert math.isfinite(job.indicator("fe", "udds")) and job.computation_time_s > 0
    out = tmp_path / "report"
    assert report_main([f"sweep_dir={real_multirun}", f"out={out}"]) == 0
    before = _digest(out)
    jobs_md = (out / "jobs.md").read_text()
    assert "2 ok, 0 unfinished, 0 failed, 2 rejected, 0 missing" in jobs_md and "broken_vehicle.toml" in jobs_md
    assert (out / "agent_curves.png").is_file() and (out / "table7_rewards.md").is_file()
    assert report_main([f"sweep_dir={real_multirun}", f"out={out}"]) == 0
    assert _digest(out) == before
