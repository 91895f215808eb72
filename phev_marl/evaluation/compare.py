"""The comparison table (the paper's Table 8, plus the DP optimum): every method on every cycle and SoC.

Every method runs through :func:`phev_marl.sim.simulate` on the same simulator; rows are ranked on
SoC-corrected fuel (docs/metrics.md). Learned methods come from run directories of the trainer
(:func:`phev_marl.train.policy.load_controller`). This module is the evaluation layer: it stands on both
:mod:`phev_marl.control` and :mod:`phev_marl.train` (docs/architecture.md). torch is imported only when a
learned method is asked for, so the baselines compare without the ``train`` extra.

Every input is checked before any work starts: the methods, the SoCs, the cycles, each run directory
(it exists, holds a checkpoint, was trained as the system of its method, and finished unless
``allow_unfinished``) and the output folder (created, or rejected when it cannot be).

Example:
    >>> import tempfile
    >>> from phev_marl.evaluation.compare import compare
    >>> from phev_marl.cycles import load
    >>> rows = compare(["rule", "aecms"], [load("udds").segment(0, 100)], [0.3], tempfile.mkdtemp(), plots=False)
    >>> [r["method"] for r in rows]
    ['rule', 'aecms']
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._io import check_output, write_text_if_changed
from phev_marl.control.dp import DPConfig, dp_fuel_to_end_soc, solve_dp
from phev_marl.control.learned import LearnedController
from phev_marl.control.ecms import AdaptiveECMSController, tune_equivalence_factor
from phev_marl.control.rule_based import RuleBasedController
from phev_marl.sim.core import Simulator
from phev_marl.sim.metrics import gap_to_optimum_pct, saving_pct
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import Controller, SimResult, simulate
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.rundir import RunInfo, check_run_dir, run_files

__all__ = ["BASELINE_METHODS", "COLUMNS", "LEARNED_METHODS", "METHODS", "SYSTEMS", "compare", "drive_cases",
           "markdown_table", "table_rows", "validate_methods"]

BASELINE_METHODS = ("rule", "ecms", "aecms", "dp")
# method name -> key under ``runs`` (``runs.multi_agent=RUN_DIR``)
LEARNED_METHODS = {"single": "single_agent", "joint": "joint", "multi": "multi_agent"}
# method name -> the ``agent.system`` its run must have been trained with
SYSTEMS = {"single": "single", "joint": "joint", "multi": "multi"}
METHODS = BASELINE_METHODS + tuple(LEARNED_METHODS)
LABELS = {"rule": "Rule-based", "ecms": "ECMS", "aecms": "Adaptive ECMS", "dp": "DP optimum",
          "single": "Single-agent", "joint": "Joint-action", "multi": "Multi-agent"}

COLUMNS = (
    "method", "cycle", "initial_soc", "fuel_l_per_100km", "fuel_corrected_l_per_100km", "soc_end",
    "soc_error_pct", "gap_to_dp_same_soc_pct", "fuel_dp_same_soc_l_per_100km", "saving_pct", "saving_corrected_pct",
    "gap_to_dp_pct", "rank", "engine_starts",
    "mode_share_ev", "mode_share_series", "mode_share_parallel", "shortfall_steps", "clamp_count",
    "intervention_steps", "adjustment_steps", "map_range_count", "over_speed_steps", "shortfall_energy_j",
    "fuel_g", "fuel_corrected_g", "fuel_map_g", "engine_start_fuel_g", "engine_starts_per_km", "distance_km",
    "wall_time_s", "detail",
)
# Summary keys copied into each row (docs/metrics.md defines them).
_SUMMARY_KEYS = ("soc_end", "soc_error_pct", "engine_starts", "engine_starts_per_km", "engine_start_fuel_g",
                 "mode_share_ev", "mode_share_series", "mode_share_parallel", "shortfall_steps", "clamp_count",
                 "intervention_steps", "adjustment_steps", "map_range_count", "over_speed_steps",
                 "shortfall_energy_j", "distance_km")
# The fuel columns of the table include the engine starts' fuel (summary "fuel_total_*"); fuel_map_g is the
# map's fuel alone (summary "fuel_g", what the environments' info reports).
_FUEL_KEYS = {"fuel_l_per_100km": "fuel_total_l_per_100km", "fuel_corrected_l_per_100km": "fuel_total_corrected_l_per_100km",
              "fuel_g": "fuel_total_g", "fuel_corrected_g": "fuel_total_corrected_g", "fuel_map_g": "fuel_g"}


_TRACE_NAMES = ("soc", "eng_speed_rad_per_s", "eng_torque_nm", "mode")
"""The trace fields the plots need."""


def validate_methods(methods: Iterable[str]) -> list[str]:
    """Lower-cased, de-duplicated method names; ValueError naming the unknown ones."""
    out: list[str] = []
    for m in methods:
        key = str(m).strip().lower()
        if key not in METHODS:
            raise ValueError(f"unknown method {m!r}; expected some of {', '.join(METHODS)} "
                             "(e.g. methods=rule,ecms,aecms,dp).")
        if key not in out:
            out.append(key)
    if not out:
        raise ValueError(f"no method given; expected some of {', '.join(METHODS)}.")
    return out


def _learned_controller(run_dir: Path):
    # Imported here on purpose: it brings torch (the ``train`` extra), which the baselines do not need.
    try:
        from phev_marl.train.policy import load_controller
    except ImportError as exc:
        raise ValueError(f"cannot load the learned policy in {str(run_dir)!r}: {exc}; the trainer "
                         "(phev_marl.train.policy, extra 'train': pip install 'phev-marl[train]') is needed.") from None
    return load_controller(run_dir)


def _run_method(method: str, cycle, soc0: float, sim: Simulator, runs: dict[str, Path],
                dp_config: DPConfig) -> tuple[SimResult, str]:
    if method == "rule":
        return simulate(RuleBasedController(), cycle, soc0, simulator=sim), ""
    if method == "ecms":
        tuning = tune_equivalence_factor(cycle, soc0, vehicle=sim.vehicle)
        return tuning.result, (f"s={tuning.equivalence_factor:.4f}, charge_sustaining={tuning.charge_sustaining}, "
                               f"iterations={tuning.iterations}")
    if method == "aecms":
        ctrl = AdaptiveECMSController()
        return simulate(ctrl, cycle, soc0, simulator=sim), f"s0={ctrl.s0}, k_p={ctrl.k_p}, k_i={ctrl.k_i}"
    if method == "dp":
        res = solve_dp(cycle, soc0, dp_config, simulator=sim)
        d = res.describe()
        return res.result, (f"grid={d['grid_soc_step']:.2e} ({d['grid_points']} pts), actions={d['n_u1']}x{d['n_u2']}, "
                            f"end SoC >= {d['soc_end_min']:.5f}, replayed end SoC={d['soc_end_replayed']:.5f}, "
                            f"constraint_met={d['constraint_met']}")
    ctrl = _learned_controller(runs[LEARNED_METHODS[method]])
    return simulate(ctrl, cycle, soc0, simulator=sim), f"run_dir={runs[LEARNED_METHODS[method]]}"


def compare(methods: Sequence[str], cycles: Sequence[Any], initial_socs: Sequence[float], out_dir: str | Path | None,
            runs: dict[str, str | Path] | None = None, dp_config: DPConfig | None = None,
            vehicle: Vehicle | None = None, plots: bool = True, verbose: bool = False,
            allow_unfinished: bool = False, policies: Mapping[str, Controller] | None = None,
            decide_per_row: bool = True) -> list[dict[str, Any]]:
    """Run ``methods`` x ``cycles`` x ``initial_socs``; write compare.csv, compare.md and plots to ``out_dir``.

    Args:
        methods: names from :data:`METHODS`.
        cycles: cycle names (``"learning"`` = the learning cycle in its fixed order) or DriveCycles.
        initial_socs: initial SoCs, each strictly inside the battery window.
        out_dir: output directory (created before any work); None writes nothing (the rows are returned).
        runs: trainer run directories by key ``single_agent``, ``joint``, ``multi_agent`` (or the method
            names ``single``, ``joint``, ``multi``). Each must have been trained as its method's system.
            A learned method without one is skipped with a note, unless nothing else is left to compare.
        dp_config: the DP's grid and action set (default :class:`DPConfig`).
        plots: write the PNG plots (needs matplotlib).
        allow_unfinished: accept runs that did not finish (``metrics.json`` fewer episodes than
            ``trainer.episodes``, or status failed); their last checkpoint is used.
        policies: more methods by name: any ``simulate`` controller (e.g. an
            :class:`~phev_marl.control.ExportedPolicy` or a
            :class:`~phev_marl.control.policy_function.FunctionPolicy` over another library's policy),
            driven on every case at once where the cycles have equal time axes (one batched drive per
            cycle length, :func:`drive_cases`). Their rows follow those of ``methods``;
            :func:`phev_marl.evaluation.evaluate_policy` is this with the baselines.
        decide_per_row: as :func:`drive_cases`.

    Returns:
        One row (dict with :data:`COLUMNS`) per run, in (cycle, initial SoC, method) order.

    Raises:
        ValueError: unknown method, initial SoC outside the window, a run directory without a checkpoint,
            of another system or unfinished, no method left to run, an output folder that cannot be made.
    """
    veh = vehicle if vehicle is not None else load_vehicle()
    sim = Simulator(veh)
    policy_ctrls = dict(policies or {})
    methods = validate_methods(methods) if (methods or not policy_ctrls) else []
    for name, ctrl in policy_ctrls.items():
        if not isinstance(name, str) or not name.strip() or name.strip().lower() in METHODS:
            raise ValueError(f"policy name {name!r} must be a non-empty name other than the methods {', '.join(METHODS)} "
                             "(e.g. policies.sb3_sac=...).")
        if not callable(ctrl):
            raise ValueError(f"policies[{name!r}] must be a simulate controller (ControllerInput -> (u_mg1, u_mg2)), "
                             f"got {type(ctrl).__name__}; wrap a policy with phev_marl.control.policy_function.FunctionPolicy.")
    bat = veh.battery
    socs = [float(s) for s in initial_socs]
    if not socs:
        raise ValueError("initial_socs is empty; give at least one, e.g. initial_socs=0.25,0.28,0.30.")
    for s in socs:
        bat.check_soc("initial_socs", s)  # the battery's one SoC rule
    cycle_objs = [_cycles.load(c) for c in cycles]
    if not cycle_objs:
        raise ValueError("cycles is empty; give at least one, e.g. cycles=learning,udds,wltc.")
    run_dirs: dict[str, Path] = {}
    for key, value in (runs or {}).items():
        k = LEARNED_METHODS.get(key, key)
        if k not in LEARNED_METHODS.values():
            raise ValueError(f"unknown run key {key!r}; expected runs.single_agent, runs.joint or runs.multi_agent.")
        if value is not None and str(value) != "":
            run_dirs[k] = Path(value)
    notes: list[str] = []
    active = []
    run_info: dict[str, RunInfo] = {}
    for m in methods:
        if m in LEARNED_METHODS:
            key = LEARNED_METHODS[m]
            if key not in run_dirs:
                notes.append(f"skipped {m}: no run directory given (runs.{key}=RUN_DIR)")
                continue
            run_info[key] = check_run_dir(run_dirs[key], system=SYSTEMS[m], allow_unfinished=allow_unfinished,
                                          key=f"runs.{key}")
            if run_info[key].status != "ok":
                notes.append(f"{m}: run {str(run_dirs[key])!r} is {run_info[key].status} ({run_info[key].reason}); "
                             "used because allow_unfinished=true")
        active.append(m)
    active += list(policy_ctrls)
    if not active:
        raise ValueError("nothing to compare: " + "; ".join(notes) + ". Give the run directories "
                         "(runs.multi_agent=DIR ...) or a baseline method (methods=rule,ecms,aecms,dp).")
    dp_cfg = dp_config if dp_config is not None else DPConfig()
    # before any work: a writable folder, not one of the compared runs' own files
    out = (check_output(out_dir, "out", folder=True, protected=[f for d in run_dirs.values() if d
                                                                 for f in run_files(d)])
           if out_dir is not None else None)
    for n in notes:
        print(f"phev-marl compare: {n}")

    record = _TRACE_NAMES if (plots and out is not None) else "summary"
    policy_runs = {name: drive_cases(ctrl, cycle_objs, socs, sim, record, decide_per_row)
                   for name, ctrl in policy_ctrls.items()}
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, str, float], dict[str, np.ndarray]] = {}
    for ci, cyc in enumerate(cycle_objs):
        for si, soc0 in enumerate(socs):
            runs_here: list[tuple[str, dict[str, Any], float, str]] = []
            for m in active:
                if m in policy_runs:
                    summary, trace, wall, detail = policy_runs[m][(ci, si)]
                else:
                    t0 = time.perf_counter()
                    res, detail = _run_method(m, cyc, soc0, sim, run_dirs, dp_cfg)
                    wall = time.perf_counter() - t0
                    summary, trace = res.summary, res.trace
                runs_here.append((m, summary, wall, detail))
                if trace:
                    traces[(m, cyc.name, soc0)] = {
                        "soc": np.concatenate([[soc0], trace["soc"]]),
                        "eng_speed_rad_per_s": trace["eng_speed_rad_per_s"].copy(),
                        "eng_torque_nm": trace["eng_torque_nm"].copy(),
                        "mode": trace["mode"].copy(),
                    }
                if verbose:
                    print(f"  {cyc.name:>20s} soc0={soc0:.3f} {m:>6s}: corrected "
                          f"{summary['fuel_total_corrected_l_per_100km']:.3f} L/100km, end SoC {summary['soc_end']:.4f} "
                          f"({wall:.1f} s)")
            rows.extend(table_rows(runs_here, cyc, soc0, sim, dp_cfg))

    if out is None:
        return rows
    _write_csv(out / "compare.csv", rows)
    _write_markdown(out / "compare.md", rows, notes)
    meta = {"methods": active, "skipped": notes, "cycles": [c.name for c in cycle_objs], "initial_socs": socs,
            "dp_config": {k: getattr(dp_cfg, k) for k in dp_cfg.__dataclass_fields__},
            "run_dirs": {k: str(v) for k, v in run_dirs.items()},
            "charge_equivalent_efficiency": veh.charge_equivalent_efficiency}
    write_text_if_changed(out / "compare.json", json.dumps(meta, indent=2, default=str) + "\n")
    if plots:
        _plots(out, rows, traces, veh, [c.name for c in cycle_objs], socs, active)
    return rows


def drive_cases(controller: Controller, cycles: Sequence[Any], socs: Sequence[float], sim: Simulator,
                record: str | Sequence[str] = "summary", decide_per_row: bool = True) -> dict[tuple[int, int], tuple[dict[str, Any], dict[str, np.ndarray], float, str]]:
    """Drive every (cycle, initial SoC) case with ``controller``, all cases of one cycle length in one
    batched :func:`~phev_marl.sim.simulate` call (one vehicle per case).

    With ``decide_per_row`` (default) a learned controller decides each vehicle on its own observation
    row while it drives here (:attr:`~phev_marl.control.learned.LearnedController.decide_per_row`):
    every case's numbers are those of a drive of its own, whatever else is in the batch. False calls
    the policy once per step on the whole batch (faster for a policy with a large per-call cost; a
    float32 product's round-off may then depend on the batch).

    Returns:
        ``(cycle index, SoC index) -> (summary, trace (T,) per recorded name, wall time share in s, detail)``;
        the wall time of a batched drive is shared equally among its cases.
    """
    cases = [(ci, si) for ci in range(len(cycles)) for si in range(len(socs))]
    groups: dict[tuple[int, bytes], list[tuple[int, int]]] = {}
    for ci, si in cases:
        c = cycles[ci]
        groups.setdefault((c.n_steps, np.asarray(c.time_s, dtype=np.float64).tobytes()), []).append((ci, si))
    out: dict[tuple[int, int], tuple[dict[str, Any], dict[str, np.ndarray], float, str]] = {}
    for members in groups.values():
        t0 = time.perf_counter()
        per_row = getattr(controller, "decide_per_row", None)
        if isinstance(controller, LearnedController):
            controller.decide_per_row = decide_per_row
        try:
            res = simulate(controller, [cycles[ci] for ci, _ in members], np.array([socs[si] for _, si in members]),
                           simulator=sim, record=record)
        finally:
            if isinstance(controller, LearnedController):
                controller.decide_per_row = per_row
        wall = (time.perf_counter() - t0) / len(members)
        detail = f"batched: {len(members)} drives at once"
        for j, key in enumerate(members):
            out[key] = (res.summary[j], {k: v[:, j] for k, v in res.trace.items()}, wall, detail)
    return out


def table_rows(runs: Sequence[tuple[str, dict[str, Any], float, str]], cycle: Any, soc0: float, sim: Simulator,
               dp_config: DPConfig) -> list[dict[str, Any]]:
    """The comparison's rows of one (cycle, initial SoC) case: one per ``(method, summary, wall time, detail)``.

    The one place the table's values are made (``compare`` and ``evaluate_policy`` both call it): the
    summary's columns (docs/metrics.md), then with a ``dp`` run among them the same-SoC gap to DP of every
    row, then the savings against rule-based, the corrected gap to DP and the rank.
    """
    group = []
    for method, s, wall, detail in runs:
        row = {"method": method, "cycle": cycle.name, "initial_soc": soc0, "wall_time_s": wall, "detail": detail}
        for key in _SUMMARY_KEYS:
            row[key] = s[key]
        for key, src in _FUEL_KEYS.items():
            row[key] = s[src]
        group.append(row)
    if any(r["method"] == "dp" for r in group):
        _same_soc_gaps(group, cycle, soc0, sim, dp_config)
    _relative_metrics(group)
    return group


def _relative(fn, value: float, base: dict[str, Any] | None, key: str) -> float:
    """``fn(value, base[key])``; NaN without a baseline row or with a baseline of zero fuel."""
    if base is None or not base[key] > 0:
        return math.nan
    return fn(value, base[key])


def _same_soc_gaps(group: list[dict[str, Any]], cyc: Any, soc0: float, sim: Simulator, dp_cfg: DPConfig) -> None:
    """For each row, the DP's raw fuel from the same initial SoC to the row's own end SoC
    (:func:`~phev_marl.control.dp.dp_fuel_to_end_soc`) and the row's raw fuel against it."""
    for r in group:
        dp_fuel = dp_fuel_to_end_soc(cyc, soc0, r["soc_end"], dp_cfg, simulator=sim)
        r["fuel_dp_same_soc_l_per_100km"] = dp_fuel
        r["gap_to_dp_same_soc_pct"] = gap_to_optimum_pct(r["fuel_l_per_100km"], dp_fuel)


def _relative_metrics(group: list[dict[str, Any]]) -> None:
    """Saving vs rule-based (raw and corrected), gap to DP (corrected) and rank: on the same-SoC gap
    where it was computed (``dp`` among the methods), else on corrected fuel."""
    by = {r["method"]: r for r in group}
    rule, dp = by.get("rule"), by.get("dp")
    for r in group:
        r["saving_pct"] = _relative(saving_pct, r["fuel_l_per_100km"], rule, "fuel_l_per_100km")
        r["saving_corrected_pct"] = _relative(saving_pct, r["fuel_corrected_l_per_100km"], rule,
                                              "fuel_corrected_l_per_100km")
        r["gap_to_dp_pct"] = _relative(gap_to_optimum_pct, r["fuel_corrected_l_per_100km"], dp,
                                       "fuel_corrected_l_per_100km")
    same_soc = all(math.isfinite(r.get("gap_to_dp_same_soc_pct", math.nan)) for r in group)
    order = sorted(group, key=lambda r: r["gap_to_dp_same_soc_pct"] if same_soc else r["fuel_corrected_l_per_100km"])
    for k, r in enumerate(order, start=1):
        r["rank"] = k


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS))
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in COLUMNS})
    write_text_if_changed(path, buf.getvalue())


def _fmt(x: Any, digits: int = 3) -> str:
    if isinstance(x, float):
        return "–" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


def _write_markdown(path: Path, rows: list[dict[str, Any]], notes: list[str]) -> None:
    write_text_if_changed(path, markdown_table(rows, notes))


def markdown_table(rows: Sequence[dict[str, Any]], notes: Sequence[str] = ()) -> str:
    """The comparison table as Markdown (what ``compare.md`` holds and ``phev-marl compare`` prints):
    one section per cycle, a row per (initial SoC, method), the same-SoC gap to DP first."""
    lines = ["# Comparison (paper Table 8 with the DP optimum)", "",
             "Fuel includes the engine starts' fuel (`engine.start_fuel_g` per start). "
             "Ranked on the same-SoC gap to DP: the method's raw fuel against the DP optimum from the same "
             "initial SoC to (at least) the method's own end SoC, which needs no price for SoC (docs/metrics.md); "
             "corrected fuel and its gap to DP follow. Saving is against rule-based. Interventions: steps where a limit moved the commanded point by more than "
             "1 W (`INTERVENTION_TOL_W`; round-off-sized adjustments are not counted); over-speed: steps beyond "
             "MG2's speed range; shortfall: steps (and kWh) of demand not delivered.", ""]
    for n in notes:
        lines.append(f"- note: {n}")
    if notes:
        lines.append("")
    cycles = list(dict.fromkeys(r["cycle"] for r in rows))
    for cyc in cycles:
        lines += [f"## {cyc}", "",
                  "| Initial SoC | Method | End SoC | SoC error (%) | Fuel (L/100 km) | DP, same end SoC (L/100 km) "
                  "| Same-SoC gap to DP (%) | Corrected fuel (L/100 km) "
                  "| Saving (%) | Corrected saving (%) | Corrected gap to DP (%) | Rank | Engine starts | Interventions "
                  "| Over-speed | Shortfall (steps / kWh) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["cycle"] != cyc:
                continue
            lines.append(f"| {r['initial_soc']:.2f} | {LABELS.get(r['method'], r['method'])} | {r['soc_end']:.3f} | "
                         f"{_fmt(r['soc_error_pct'], 2)} | {_fmt(r['fuel_l_per_100km'])} | "
                         f"{_fmt(r.get('fuel_dp_same_soc_l_per_100km', math.nan))} | "
                         f"{_fmt(r.get('gap_to_dp_same_soc_pct', math.nan), 2)} | "
                         f"{_fmt(r['fuel_corrected_l_per_100km'])} | {_fmt(r['saving_pct'], 2)} | "
                         f"{_fmt(r['saving_corrected_pct'], 2)} | {_fmt(r['gap_to_dp_pct'], 2)} | {r['rank']} | "
                         f"{r['engine_starts']} | {r['intervention_steps']} | {r['over_speed_steps']} | "
                         f"{r['shortfall_steps']} / {r['shortfall_energy_j'] / 3.6e6:.3f} |")
        lines.append("")
    return "\n".join(lines)


def _plots(out: Path, rows, traces, veh: Vehicle, cycle_names: list[str], socs: list[float],
           methods: list[str]) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("phev-marl compare: matplotlib is missing, no plots written (pip install 'phev-marl[train]').")
        return
    safe = {c: c.replace("[", "_").replace("]", "").replace(",", "-").replace(":", "-") for c in cycle_names}
    # SoC traces: one panel per initial SoC.
    for cyc in cycle_names:
        fig, axes = plt.subplots(1, len(socs), figsize=(5 * len(socs), 3.6), squeeze=False, sharey=True)
        for ax, soc0 in zip(axes[0], socs):
            for m in methods:
                tr = traces[(m, cyc, soc0)]
                ax.plot(np.arange(tr["soc"].size), tr["soc"], label=LABELS.get(m, m), lw=1.0)
            ax.set_title(f"{cyc}, initial SoC {soc0:.2f}")
            ax.set_xlabel("time (s)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("SoC")
        axes[0][-1].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"soc_{safe[cyc]}.png", dpi=110)
        plt.close(fig)
    # Engine operating points over the fuel map (BSFC contours), middle initial SoC.
    fm, tmax = veh.engine.fuel_map, veh.engine.max_torque
    w, t = np.meshgrid(fm.x, fm.y, indexing="ij")
    with np.errstate(divide="ignore", invalid="ignore"):
        bsfc = fm.z / (w * t) * 3.6e6  # g/kWh
    tcap = np.interp(fm.x, tmax.x, tmax.y)
    bsfc = np.where((t > 0) & (t <= tcap[:, None] * 1.001), bsfc, np.nan)
    rpm = 60.0 / (2 * np.pi)
    soc_mid = socs[len(socs) // 2]
    for cyc in cycle_names:
        fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.6), squeeze=False,
                                 sharey=True)
        for ax, m in zip(axes[0], methods):
            cs = ax.contour(w * rpm, t, bsfc, levels=[220, 230, 240, 250, 270, 300, 350, 450], colors="0.6",
                            linewidths=0.7)
            ax.clabel(cs, fontsize=6)
            ax.plot(tmax.x * rpm, tmax.y, "k-", lw=1.2)
            tr = traces[(m, cyc, soc_mid)]
            on = tr["mode"] >= 1
            ax.scatter(tr["eng_speed_rad_per_s"][on] * rpm, tr["eng_torque_nm"][on], s=5, alpha=0.5,
                       c=np.where(tr["mode"][on] == 2, "tab:red", "tab:blue"))
            ax.set_title(f"{LABELS.get(m, m)} ({cyc}, {soc_mid:.2f})", fontsize=9)
            ax.set_xlabel("engine speed (rpm)")
        axes[0][0].set_ylabel("engine torque (N m); blue series, red parallel")
        fig.tight_layout()
        fig.savefig(out / f"engine_{safe[cyc]}.png", dpi=110)
        plt.close(fig)
    # Bars of corrected fuel per method, grouped by (cycle, initial SoC).
    groups = [(c, s) for c in cycle_names for s in socs]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(groups) * max(1, len(methods)) / 3), 4))
    width = 0.8 / max(1, len(methods))
    for k, m in enumerate(methods):
        vals = []
        for c, s in groups:
            r = next((r for r in rows if r["method"] == m and r["cycle"] == c and r["initial_soc"] == s), None)
            vals.append(r["fuel_corrected_l_per_100km"] if r else np.nan)
        ax.bar(np.arange(len(groups)) + k * width, vals, width, label=LABELS.get(m, m))
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{c}\n{s:.2f}" for c, s in groups], fontsize=7)
    ax.set_ylabel("SoC-corrected fuel (L/100 km)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fuel_corrected.png", dpi=110)
    plt.close(fig)
