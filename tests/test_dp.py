"""DP optimum: exhaustive-search agreement, the end-SoC constraint, optimality against every controller."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from phev_marl.control import (
    AdaptiveECMSController,
    DPConfig,
    RuleBasedController,
    action_grid,
    convergence_check,
    from_actions,
    solve_dp,
    tune_equivalence_factor,
)
from phev_marl.cycles import load
from phev_marl.sim import Simulator, simulate

# DP's stated fuel tolerance: the grid/action-set convergence criterion (docs/baselines.md).
DP_FUEL_TOL = 0.005


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


def _brute_force(cycle, soc0, n_u1, n_u2, sim, soc_end_min, credit):
    """Every action sequence through simulate (chunks of vehicles), exact SoC; the least objective."""
    u1, u2 = action_grid(n_u1, n_u2)
    steps = cycle.n_steps
    seqs = np.array(list(itertools.product(range(u1.size), repeat=steps)))  # (S, T)
    best, best_seq = np.inf, None
    for lo in range(0, len(seqs), 1500):
        chunk = seqs[lo:lo + 1500]
        res = simulate(from_actions(u1[chunk].T, u2[chunk].T), cycle, np.full(len(chunk), soc0), simulator=sim)
        obj = np.array([s["fuel_total_corrected_g"] if credit else s["fuel_total_g"] for s in res.summary])
        end = np.array([s["soc_end"] for s in res.summary])
        obj[end < soc_end_min - 1e-12] = np.inf
        k = int(np.argmin(obj))
        if obj[k] < best:
            best, best_seq = float(obj[k]), chunk[k]
    return best, best_seq


@pytest.mark.parametrize("credit", [False, True])
@pytest.mark.parametrize("prune", [True, False])
def test_dp_matches_exhaustive_search(sim, credit, prune):
    # 6 steps of accelerating WLTC near 75 km/h (parallel possible) x 6 actions: 46656 sequences.
    cycle = load("wltc").segment(866, 872)
    soc0 = 0.3
    cfg = DPConfig(soc_step=1e-5, n_u1=3, n_u2=2, prune=prune, credit_surplus=credit, soc_bounds=(0.28, 0.32))
    dp = solve_dp(cycle, soc0, cfg, simulator=sim)
    best, _ = _brute_force(cycle, soc0, 3, 2, sim, dp.soc_end_min, credit)
    assert dp.constraint_met
    assert dp.objective_replay_g == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert dp.objective_pred_g == pytest.approx(dp.objective_replay_g, rel=1e-6)


def test_dp_end_soc_meets_constraint_ge_and_eq(sim):
    cycle = load("udds").segment(0, 200)
    ge = solve_dp(cycle, 0.28, DPConfig(soc_step=5e-4, n_u1=11, n_u2=6), simulator=sim)
    assert ge.constraint_met
    assert ge.summary["soc_end"] >= 0.28 - 1e-9
    assert ge.summary["shortfall_steps"] == 0
    # "eq" bounds the end SoC from above too; its band must be wider than the conservative erosion
    # (up to one grid step per step, docs/baselines.md): a fine grid on a narrow band.
    eq = solve_dp(cycle, 0.28, DPConfig(soc_step=1e-5, n_u1=6, n_u2=4, terminal="eq", soc_tol=5e-3,
                                        soc_bounds=(0.2, 0.35)), simulator=sim)
    assert eq.constraint_met
    assert abs(eq.summary["soc_end"] - 0.28) <= 5e-3 + 1e-9
    d = ge.describe()
    for key in ("grid_soc_step", "grid_points", "n_actions", "soc_tol", "soc_end_min", "soc_end_replayed"):
        assert key in d


def test_dp_is_at_or_below_every_controller(sim):
    """The DP of the ranking metric (corrected fuel, end SoC >= initial) bounds every controller from below;
    the charge-sustaining DP (raw fuel, the default) bounds the raw fuel of every controller that ends at or
    above the initial SoC. Both within DP_FUEL_TOL (the rule-based and adaptive ECMS commands are continuous,
    the DP's are on a 21 x 11 grid that contains the ECMS grid)."""
    cycle = load("udds").segment(0, 400)
    soc0 = 0.28
    cfg = DPConfig(soc_step=2e-4, n_u1=21, n_u2=11)
    dp_corr = solve_dp(cycle, soc0, DPConfig(**{**cfg.__dict__, "credit_surplus": True}), simulator=sim)
    dp_raw = solve_dp(cycle, soc0, cfg, simulator=sim)
    tuning = tune_equivalence_factor(cycle, soc0, tol=0.01)   # start costs: end SoC moves in ~0.01 steps here
    assert tuning.charge_sustaining
    others = {
        "rule": simulate(RuleBasedController(), cycle, soc0, simulator=sim).summary,
        "ecms": tuning.result.summary,
        "aecms": simulate(AdaptiveECMSController(), cycle, soc0, simulator=sim).summary,
        "dp_raw": dp_raw.summary,
    }
    assert dp_corr.constraint_met and dp_raw.constraint_met
    for name, s in others.items():
        assert dp_corr.summary["fuel_total_corrected_g"] <= s["fuel_total_corrected_g"] * (1 + DP_FUEL_TOL), name
        if s["soc_end"] >= soc0:
            assert dp_raw.summary["fuel_total_g"] <= s["fuel_total_g"] * (1 + DP_FUEL_TOL), name


def test_dp_convergence_fast():
    cycle = load("udds").segment(0, 300)
    conv = convergence_check(cycle, 0.28, DPConfig(soc_step=2e-4, n_u1=11, n_u2=11))
    assert abs(conv["change_grid_pct"]) < conv["threshold_pct"]
    assert abs(conv["change_actions_pct"]) < 2.0  # coarse action set; the benchmark checks 21 -> 41 < 0.5 %


@pytest.mark.slow
def test_dp_convergence_wltc():
    conv = convergence_check("wltc", 0.28, DPConfig(soc_step=1e-4, n_u1=41, n_u2=21))
    assert conv["converged"], conv


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"soc_step": 0.0}, "soc_step"),
        ({"n_u1": 1}, "n_u1"),
        ({"terminal": "le"}, "terminal"),
        ({"soc_tol": -1.0}, "soc_tol"),
        ({"terminal": "eq", "soc_tol": 0.0}, "soc_tol >= soc_step"),
        ({"soc_bounds": (0.5, 0.4)}, "soc_bounds"),
    ],
)
def test_dp_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DPConfig(**kwargs)


def test_dp_rejects_bad_problem(sim):
    cycle = load("udds").segment(0, 20)
    with pytest.raises(ValueError, match="outside the SoC window"):
        solve_dp(cycle, 0.95, DPConfig(soc_step=1e-3, n_u1=3, n_u2=3), simulator=sim)
    with pytest.raises(ValueError, match="inside the battery window"):
        solve_dp(cycle, 0.3, DPConfig(soc_step=1e-3, n_u1=3, n_u2=3, soc_bounds=(0.1, 0.5)), simulator=sim)
    with pytest.raises(ValueError, match="outside the DP grid"):
        solve_dp(cycle, 0.3, DPConfig(soc_step=1e-3, n_u1=3, n_u2=3, soc_bounds=(0.4, 0.5)), simulator=sim)


def test_dp_with_a_terminal_soc(sim):
    """DP from SoC0 to (at least) SoC_end: the default terminal is SoC0 (the same answer), the fuel is
    non-increasing as SoC_end falls, and the end SoC meets each target."""
    cycle = load("udds").segment(0, 300)
    cfg = DPConfig(soc_step=5e-4, n_u1=11, n_u2=6)
    base = solve_dp(cycle, 0.28, cfg, simulator=sim)
    same = solve_dp(cycle, 0.28, cfg, simulator=sim, terminal_soc=0.28)
    assert same.summary == base.summary and same.objective_replay_g == base.objective_replay_g
    fuels = []
    for target in (0.30, 0.29, 0.28, 0.27, 0.26):
        r = solve_dp(cycle, 0.28, cfg, simulator=sim, terminal_soc=target)
        assert r.constraint_met and r.summary["soc_end"] >= target - 1e-9, target
        fuels.append(r.summary["fuel_total_g"])
    assert all(a >= b - 1e-9 for a, b in zip(fuels, fuels[1:])), fuels
    assert fuels[0] > fuels[-1]  # ending higher costs fuel
    with pytest.raises(ValueError, match="terminal_soc"):
        solve_dp(cycle, 0.28, cfg, simulator=sim, terminal_soc=0.95)


def test_same_soc_gap_is_never_negative_beyond_the_dp_tolerance(tmp_path):
    """In compare, every method's raw fuel is at or above the DP's from the same initial SoC to the
    method's own end SoC (within DP_FUEL_TOL); the DP row itself is at zero."""
    import math

    from phev_marl.evaluation.compare import compare

    cycle = load("udds").segment(0, 300)
    rows = compare(["rule", "ecms", "aecms", "dp"], [cycle], [0.28], tmp_path, plots=False,
                   dp_config=DPConfig(soc_step=1e-4, n_u1=41, n_u2=21))
    for r in rows:
        assert math.isfinite(r["gap_to_dp_same_soc_pct"]), r["method"]
        assert r["gap_to_dp_same_soc_pct"] >= -100 * DP_FUEL_TOL, (r["method"], r["gap_to_dp_same_soc_pct"])
    dp = [r for r in rows if r["method"] == "dp"][0]
    assert abs(dp["gap_to_dp_same_soc_pct"]) <= 100 * DP_FUEL_TOL
    assert sorted(r["rank"] for r in rows) == [1, 2, 3, 4]
    assert "Same-SoC gap to DP" in (tmp_path / "compare.md").read_text()
