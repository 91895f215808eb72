"""Controllers, metrics, compare and the CLI: interface, charge sustaining, hand-computed metrics, bad inputs."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from phev_marl.control import (
    AdaptiveECMSController,
    Controller,
    DPConfig,
    ECMSController,
    RuleBasedController,
    RuleParams,
    action_grid,
    from_actions,
    tune_equivalence_factor,
)
from phev_marl._cli_args import parse_overrides
from phev_marl.control import cli as control_cli
from phev_marl.control.cli import dp_main
from phev_marl.evaluation import compare
from phev_marl.evaluation.cli import compare_main
from phev_marl.evaluation.compare import COLUMNS, _relative_metrics
from phev_marl.train.rundir import check_run_dir
from phev_marl.cycles import load
from phev_marl.sim import Simulator, load_vehicle, simulate, summarize
from phev_marl.sim import kernel as K

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def short_cycle():
    return load("udds").segment(0, 150)


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


# ------------------------------------------------------------------------------------------ interface
@pytest.mark.parametrize("ctrl", [RuleBasedController(), ECMSController(2.7), AdaptiveECMSController(),
                                  from_actions(np.zeros(150), np.ones(150))])
def test_every_controller_follows_the_interface_and_the_cycle(ctrl, short_cycle, sim):
    assert isinstance(ctrl, Controller)
    res = simulate(ctrl, short_cycle, 0.3, simulator=sim)
    assert res.summary["shortfall_steps"] == 0
    assert abs(res.summary["energy_residual_j"]) < 1e-3 * max(1.0, res.summary["fuel_g"])


def test_batched_ecms_equals_single_runs(short_cycle, sim):
    socs = np.array([0.25, 0.3])
    batch = simulate(ECMSController(2.7), short_cycle, socs, simulator=sim).summary
    for i, s0 in enumerate(socs):
        single = simulate(ECMSController(2.7), short_cycle, float(s0), simulator=sim).summary
        assert batch[i]["fuel_g"] == single["fuel_g"]
        assert batch[i]["soc_end"] == single["soc_end"]


def test_open_loop_replays_and_rejects_bad_sequences(short_cycle, sim):
    u1 = np.full(short_cycle.n_steps, 0.3)
    u2 = np.ones(short_cycle.n_steps)
    res = simulate(from_actions(u1, u2), short_cycle, 0.3, simulator=sim)
    np.testing.assert_array_equal(res.trace["u_mg1"], u1)
    with pytest.raises(ValueError, match="same shape"):
        from_actions(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        from_actions(np.array([np.nan]), np.array([0.0]))
    with pytest.raises(ValueError, match="has 10 steps but the cycle"):
        simulate(from_actions(np.zeros(10), np.ones(10)), short_cycle, 0.3, simulator=sim)


def test_action_grid_contains_ev_and_rejects_bad_sizes():
    u1, u2 = action_grid(21, 11)
    assert u1.size == 231
    assert np.any((u1 == 0.0) & (u2 == 1.0))
    with pytest.raises(ValueError, match="n_u2 must be an integer >= 2"):
        action_grid(3, 1)


# ------------------------------------------------------------------------------------- controllers
def test_rule_based_is_roughly_charge_sustaining(sim):
    cyc = load("udds")
    for soc0 in (0.25, 0.30):
        s = simulate(RuleBasedController(), cyc, soc0, simulator=sim).summary
        assert abs(s["soc_end"] - soc0) < 0.05
        # From 0.25 (below soc_on) the engine must run; from 0.30 UDDS (1.0 kWh at the wheels) ends above
        # soc_on = 0.26 in EV, so whether it starts depends on the model's losses.
        assert s["engine_starts"] > 0 or soc0 > 0.26


@pytest.mark.parametrize("kwargs, match", [({"soc_on": 0.3, "soc_off": 0.3}, "hysteresis"),
                                           ({"p_on_w": 1e3, "p_off_w": 2e3}, "p_off_w"),
                                           ({"soc_target": 1.5}, "soc_target"),
                                           ({"u_load": 2.0}, "u_load")])
def test_rule_params_reject_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RuleParams(**kwargs)


def test_ecms_bisection_reaches_charge_sustaining():
    # With engine start costs the end SoC moves in steps of one engine run (about 0.01 SoC here), so the
    # 400 s segment is tuned to 0.01 (the whole cycles reach the default 0.005, docs/baselines.md).
    cyc = load("udds").segment(0, 400)
    for soc0 in (0.25, 0.3):
        tuning = tune_equivalence_factor(cyc, soc0, tol=0.01)
        assert tuning.charge_sustaining
        assert abs(tuning.result.summary["soc_end"] - soc0) <= 0.01
        assert tuning.bracket[0] <= tuning.equivalence_factor <= tuning.bracket[1]


def test_ecms_end_soc_grows_with_the_equivalence_factor(short_cycle, sim):
    ends = [simulate(ECMSController(s), short_cycle, 0.3, simulator=sim).summary["soc_end"] for s in (1.0, 2.5, 4.0)]
    assert ends[0] <= ends[1] <= ends[2]


def test_ecms_rejects_bad_factors():
    with pytest.raises(ValueError, match="equivalence_factor must be > 0"):
        ECMSController(-1.0)
    with pytest.raises(ValueError, match="s_min"):
        AdaptiveECMSController(s_min=5.0, s_max=1.0)
    with pytest.raises(ValueError, match="outside the SoC window"):
        tune_equivalence_factor(load("udds").segment(0, 20), 0.9)


# ------------------------------------------------------------------------------------------ metrics
def test_metric_definitions_on_a_constructed_trajectory():
    veh = load_vehicle()
    steps = 4
    trace = {name: np.zeros((steps, 1)) for name in K.FIELDS}
    trace["fuel_rate_g_per_s"][:, 0] = [0.0, 1.0, 2.0, 0.0]
    trace["mode"][:, 0] = [0, 1, 2, 0]
    trace["soc"][:, 0] = [0.299, 0.298, 0.297, 0.296]
    trace["shortfall_nm"][:, 0] = [0.0, 0.0, 5.0, 0.0]
    trace["clamp_flags"][:, 0] = [0, K.B_MG2, K.B_MAP, K.B_MG2 | K.B_ENG]
    distance_km = 0.05
    s = summarize(trace, np.array([0.3]), distance_km, veh, 1.0)[0]
    fuel_g = 3.0
    assert veh.engine.start_fuel_g == pytest.approx(0.88)
    assert s["fuel_g"] == pytest.approx(fuel_g)
    assert s["engine_start_fuel_g"] == pytest.approx(0.88)
    assert s["fuel_total_g"] == pytest.approx(fuel_g + 0.88)      # the map's fuel plus one start
    assert s["engine_starts_per_km"] == pytest.approx(1 / distance_km)
    assert s["fuel_l_per_100km"] == pytest.approx(fuel_g / 745.0 / distance_km * 100.0)
    e_j = 0.004 * 54.3 * 3600.0 * 350.0            # SoC drop x capacity x OCV
    corrected = fuel_g + e_j / (veh.charge_equivalent_efficiency * 42600.0)
    assert s["fuel_corrected_g"] == pytest.approx(corrected)
    assert s["soc_error_pct"] == pytest.approx(0.004 / 0.3 * 100.0)
    assert s["engine_starts"] == 1
    assert s["mode_share_series"] == pytest.approx(0.25) and s["mode_share_ev"] == pytest.approx(0.5)
    assert s["shortfall_steps"] == 1
    assert s["clamp_count"] == 2                      # map-range reads are counted apart
    assert s["intervention_steps"] == 0 and s["adjustment_steps"] == 2   # clamp_change_w is 0 here
    assert s["map_range_count"] == 1 and s["over_speed_steps"] == 0
    trace["clamp_change_w"][:, 0] = [0.0, 5.0, 1e3, 1e-9]
    trace["clamp_flags"][:, 0] = [0, K.B_MG2, K.B_MAP | K.B_OVERSPEED, K.B_MG2 | K.B_ENG]
    s = summarize(trace, np.array([0.3]), distance_km, veh, 1.0)[0]
    assert s["intervention_steps"] == 1 and s["adjustment_steps"] == 1 and s["over_speed_steps"] == 1
    group = [{"method": "rule", "fuel_l_per_100km": 5.0, "fuel_corrected_l_per_100km": 5.5},
             {"method": "dp", "fuel_l_per_100km": 4.0, "fuel_corrected_l_per_100km": 4.4},
             {"method": "ecms", "fuel_l_per_100km": 4.5, "fuel_corrected_l_per_100km": 4.62}]
    _relative_metrics(group)
    rule, dp, ecms = group
    assert ecms["saving_pct"] == pytest.approx(10.0)
    assert ecms["saving_corrected_pct"] == pytest.approx((5.5 - 4.62) / 5.5 * 100)
    assert ecms["gap_to_dp_pct"] == pytest.approx(5.0)
    assert (dp["rank"], ecms["rank"], rule["rank"]) == (1, 2, 3)
    assert rule["saving_pct"] == 0.0 and dp["gap_to_dp_pct"] == 0.0


# ------------------------------------------------------------------------------------------ compare
def test_compare_tiny_config_writes_every_file(tmp_path, capsys):
    cyc = load("udds").segment(0, 200)
    rows = compare(["rule", "ecms", "aecms", "dp", "multi"], [cyc], [0.25], tmp_path,
                   dp_config=DPConfig(soc_step=1e-3, n_u1=5, n_u2=5))
    assert "skipped multi" in capsys.readouterr().out
    for name in ("compare.csv", "compare.md", "compare.json", "fuel_corrected.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert list(tmp_path.glob("soc_*.png")) and list(tmp_path.glob("engine_*.png"))
    with open(tmp_path / "compare.csv") as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0]) == list(COLUMNS)
    assert [r["method"] for r in table] == ["rule", "ecms", "aecms", "dp"]
    assert sorted(r["rank"] for r in rows) == [1, 2, 3, 4]
    assert float(table[3]["gap_to_dp_pct"]) == 0.0


def test_compare_rejects_bad_inputs(tmp_path):
    cyc = load("udds").segment(0, 20)
    with pytest.raises(ValueError, match="unknown method 'fuzzy'"):
        compare(["rule", "fuzzy"], [cyc], [0.3], tmp_path)
    with pytest.raises(ValueError, match="outside the SoC window"):
        compare(["rule"], [cyc], [0.95], tmp_path)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"has no checkpoint .*checkpoints.*\.pt"):
        compare(["multi"], [cyc], [0.3], tmp_path, runs={"multi_agent": run})
    with pytest.raises(ValueError, match="does not exist"):
        check_run_dir(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="unknown run key"):
        compare(["rule"], [cyc], [0.3], tmp_path, runs={"double_agent": run})


def test_cli_prints_errors_and_exits_nonzero(tmp_path, capsys):
    assert compare_main(["methods=rule,fuzzy", f"out={tmp_path}"]) == 2
    assert "unknown method 'fuzzy'" in capsys.readouterr().err
    assert compare_main(["methods=rule", "cycles=udds", "initial_socs=0.05", f"out={tmp_path}"]) == 2
    assert "outside the SoC window" in capsys.readouterr().err
    assert dp_main(["cycle=udds"]) == 2
    assert "initial_soc" in capsys.readouterr().err
    assert compare_main(["colour=red"]) == 2
    assert "unknown argument" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not key=value"):
        parse_overrides(["methods"])


def test_dp_cli_saves_the_trajectory(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(control_cli, "_cycles", SimpleNamespace(load=lambda name: load("udds").segment(0, 60)))
    out = tmp_path / "dp"
    assert dp_main(["cycle=udds", "initial_soc=0.3", "soc_step=1e-3", "n_u1=5", "n_u2=5", f"out={out}"]) == 0
    text = capsys.readouterr().out
    assert "fuel_corrected_l_per_100km" in text and "grid_soc_step" in text
    data = np.load(out / "trajectory.npz")
    assert data["u_mg1"].shape == (60,)
    assert (out / "trajectory.csv").exists() and (out / "dp.json").exists()


def test_control_imports_without_torch():
    code = ("import sys, phev_marl.control, phev_marl.control.cli; "
            "bad = [m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT),
                                                                            "PATH": "/usr/bin:/bin"})
