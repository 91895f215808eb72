"""``phev-marl report``: tables, verdicts and figures of one or more Hydra multirun sweeps.

    phev-marl report sweep_dir=multirun/relevance_ratio/2026-12-13_17-00-00 [out=DIR]
    phev-marl report sweep_dir=DIR_A,DIR_B,DIR_C out=report   # e.g. the three Table 6 groups

Keys (``key=value``):

* ``sweep_dir`` (required): one or more ``hydra.sweep.dir``, comma-separated.
* ``out``: output folder; default ``<sweep_dir>/report`` for one sweep, ``report`` for several.
* ``fe_cycle``: evaluation cycle of FE; default the first of ``trainer.eval_cycles``.
* ``ce_window`` / ``ce_band``: convergence window and band; default each job's trainer values.
* ``level``: confidence level of the intervals (default 0.95).
* ``std_from``: fraction of the episodes skipped for the reward std (default 0.2, Table 7).
* ``figures``: ``true`` | ``false`` (default true).

Written per sweep (into ``out`` for one sweep, ``out/<name>/`` for several): ``jobs.csv`` and
``jobs.md`` (one row per job, failures included), ``settings.csv`` / ``settings.md`` (mean and 95 %
t interval over seeds per setting, with verdicts), ``soc_fuel.md`` (Tables 3 and 5),
``table7_rewards.md`` (Table 7), ``sensitivity.md`` (its Table 6 rows) and the PNGs
``rewards_by_setting.png``, ``indicators.png`` (CT, CE, FE and the same-SoC gap to DP),
``agent_curves.png`` (``fig11_agent_curves.png`` for a relevance-ratio sweep) and ``soc_traces.png``
(the best and the worst job's SoC on WLTC beside DP's; it loads those two runs' policies). Across
sweeps: ``table6.md``, ``table6.png`` (the ``L_s`` bars) and ``report.md`` (the index).
A re-run on unchanged sweeps rewrites nothing.

Example:
    >>> report_main(["sweep_dir=multirun/relevance_ratio/2026-12-13_17-00-00"])  # doctest: +SKIP
    0
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phev_marl._cli_args import as_bool, as_float, as_int, parse_overrides
from phev_marl._io import check_output
from phev_marl._validate import integer, number
from phev_marl.analysis.figures import (
    plot_agent_curves,
    plot_indicators,
    plot_rewards_by_setting,
    plot_sensitivity,
    plot_soc_traces,
)
from phev_marl.analysis.sensitivity import PAPER_TABLE6, group_sensitivity, table6_markdown
from phev_marl.analysis.stats import Verdict, format_ci, mean_ci, verdict_best
from phev_marl.analysis.sweep import (
    DEFAULT_STD_FROM,
    STATUSES,
    Sweep,
    csv_text,
    markdown_table,
    read_sweep,
    write_job_table,
    write_text,
)
from phev_marl.train.rundir import run_files

from phev_marl._cli_args import COMMAND_ARGS

__all__ = ["report_main", "build_report", "Report", "REPORT_KEYS", "PAPER_TABLE3", "PAPER_TABLE5", "PAPER_TABLE7"]

REPORT_KEYS: tuple[str, ...] = tuple(COMMAND_ARGS["report"])
"""The keys ``phev-marl report`` accepts."""

PAPER_TABLE3: dict[str, tuple[float | None, float | None]] = {
    "2.1": (0.311, 4.620), "2.2": (0.294, 4.547), "2.3": (0.303, 4.589), "2.4": (0.316, 4.726), "2.5": (None, None)}
"""The paper's Table 3 (learning rates, learning cycle, initial SoC 0.28): group -> (end SoC, L/100 km)."""

PAPER_TABLE5: dict[str, tuple[float | None, float | None]] = {
    "3.1": (0.294, 4.547), "3.2": (0.313, 4.689), "3.3": (0.309, 4.625)}
"""The paper's Table 5 (OU noise): group -> (end SoC, L/100 km)."""

PAPER_TABLE7: dict[float, dict[str, tuple[float, float]]] = {
    0.0: {"A": (-4782.1, 48.064), "B": (-1018.8, 48.064)},
    0.2: {"A": (-4803.3, 46.621), "B": (-999.1, 46.621)},
}
"""The paper's Table 7: R_rel -> agent -> (average reward over 200 episodes, std over episodes 40-200)."""

FIG11_RATIOS: tuple[float, ...] = (0.0, 0.2, 0.6)
"""The relevance ratios of the paper's Fig. 11."""


@dataclass
class Report:
    """What :func:`build_report` read and wrote.

    Attributes:
        sweeps: the sweeps read.
        files: every file written or confirmed unchanged, sorted.
        verdicts: ``{sweep name: [Verdict, ...]}``.
        out: the output folder.
    """

    sweeps: list[Sweep]
    files: list[Path] = field(default_factory=list)
    verdicts: dict[str, list[Verdict]] = field(default_factory=dict)
    out: Path = Path("report")


# -- argument parsing ---------------------------------------------------------------------------------


def _parse(argv: Sequence[str]) -> dict[str, str]:
    args = parse_overrides(list(argv), REPORT_KEYS,
                           "sweep_dir=multirun/relevance_ratio/2026-12-13_17-00-00 out=report")
    if not args.get("sweep_dir"):
        raise ValueError("sweep_dir is required: phev-marl report sweep_dir=multirun/<run_name>/<date> [out=DIR].")
    return args


def _number(args: dict[str, str], key: str, cast: type, low: float, high: float | None, default: Any) -> Any:
    """``args[key]`` read as ``cast`` and checked by the project's validator (floats: in ``(low, high)``;
    ints: ``>= low``), or ``default`` when absent."""
    if key not in args:
        return default
    if cast is int:
        return integer(key, as_int(key, args[key]), low=int(low))
    return number(key, as_float(key, args[key]), low=low, high=high, low_open=True, high_open=True)


# -- per-sweep tables ---------------------------------------------------------------------------------


def _paper_group(sweep: Sweep, label: str) -> str | None:
    m = re.search(r"g(\d)_(\d)", label)
    if m:
        return f"{m.group(1)}.{m.group(2)}"
    m = re.search(r"critic_depth=(\d+)", label)
    if m and sweep.name == "critic_depth":
        return f"1.{int(m.group(1)) - 1}"
    return None


def _setting_value(sweep: Sweep, label: str, key: str) -> float:
    for j in sweep.settings().get(label, []):
        if key in j.config:
            try:
                return float(j.config[key])
            except (TypeError, ValueError):
                return float("nan")
    return float("nan")


def _settings_table(sweep: Sweep, level: float, std_from: float) -> tuple[list[str], list[list[Any]], list[list[str]]]:
    cycles, agents = sweep.eval_cycles, sweep.agents
    cols = ["setting", "ok/jobs", "seeds", "not converged", "ct_s", "ce"]
    for c in cycles:
        cols += [f"gap_dp_same_soc_{c}", f"fe_{c}", f"fe_corr_{c}", f"soc_end_{c}", f"soc_error_{c}"]
    for a in (*agents, "total"):
        cols += [f"reward_mean_{a}", f"reward_std_{a}"]
    raw_rows: list[list[Any]] = []
    md_rows: list[list[str]] = []
    for label, jobs in sweep.settings().items():
        ok = [j for j in jobs if j.ok]
        seeds = " ".join(str(j.seed) for j in ok)
        censored = sum(1 for j in ok if j.ce is None)
        cells: list[Any] = [label, f"{len(ok)}/{len(jobs)}", seeds, censored]
        md: list[str] = [label, f"{len(ok)}/{len(jobs)}", seeds or "-", f"{censored}/{len(ok)}"]
        cis = [mean_ci([j.computation_time_s for j in ok], level),
               mean_ci([j.indicator("ce") for j in ok], level)]
        for c in cycles:
            cis += [mean_ci([j.indicator("gap", c) for j in ok], level),
                    mean_ci([j.indicator("fe_raw", c) for j in ok], level),
                    mean_ci([j.indicator("fe", c) for j in ok], level),
                    mean_ci([j.indicator("soc_end", c) for j in ok], level),
                    mean_ci([j.indicator("soc_error", c) for j in ok], level)]
        stats = [j.reward_stats(std_from) for j in ok]
        for a in (*agents, "total"):
            cis += [mean_ci([s[a][0] for s in stats if a in s], level), mean_ci([s[a][1] for s in stats if a in s], level)]
        for ci in cis:
            cells += [ci.mean, ci.low, ci.high]
            md.append(format_ci(ci, 4))
        raw_rows.append(cells)
        md_rows.append(md)
    csv_cols = cols[:4]
    for c in cols[4:]:
        csv_cols += [c, f"{c}_low", f"{c}_high"]
    return csv_cols, raw_rows, [cols, *md_rows]


def _verdicts(sweep: Sweep, level: float, fe_cycle: str | None) -> list[Verdict]:
    groups = sweep.settings()
    cycle = fe_cycle if fe_cycle is not None else (sweep.eval_cycles[0] if sweep.eval_cycles else None)
    out: list[Verdict] = []
    if len(groups) < 2:
        return out

    def vals(fn) -> dict[str, list[float]]:  # noqa: ANN001
        return {lab: [fn(j) for j in jobs if j.ok] for lab, jobs in groups.items()}

    out.append(verdict_best(vals(lambda j: j.reward_stats()["total"][0] if j.curves else float("nan")),
                            higher_is_better=True, what="total episode reward (per-job mean over episodes)", level=level))
    out.append(verdict_best(vals(lambda j: j.reward_stats()["total"][1] if j.curves else float("nan")),
                            higher_is_better=False, what="reward std after the first 20 % (stability)", level=level))
    if cycle is not None:
        if any(j.gap for jobs in groups.values() for j in jobs if j.ok):
            for c in [cycle, *(c for c in sweep.eval_cycles if c != cycle)]:  # the gap on every test cycle
                out.append(verdict_best(vals(lambda j, c=c: j.indicator("gap", c)), higher_is_better=False,
                                        what=f"same-SoC gap to DP on {c}", level=level))
        out.append(verdict_best(vals(lambda j: j.indicator("fe", cycle)), higher_is_better=False,
                                what=f"SoC-corrected fuel on {cycle}", level=level))
    out.append(verdict_best(vals(lambda j: j.indicator("ct")), higher_is_better=False, what="computation time",
                            level=level))
    out.append(verdict_best(vals(lambda j: j.indicator("ce")), higher_is_better=False, what="convergence episode",
                            level=level))
    return out


def _soc_fuel_md(sweep: Sweep, level: float) -> str:
    cycles = sweep.eval_cycles
    paper = PAPER_TABLE3 if sweep.name == "learning_rate" else PAPER_TABLE5 if sweep.name == "ou_noise" else {}
    title = {"learning_rate": "Table 3", "ou_noise": "Table 5"}.get(sweep.name, "Tables 3/5 analogue")
    cols = ["setting", "paper group", "initial SoC"]
    for c in cycles:
        cols += [f"gap to DP {c} [%]", f"end SoC {c}", f"SoC error {c} [%]", f"FE {c} [L/100km]", f"FE corrected {c}"]
    cols += ["paper end SoC", "paper FE [L/100km]"]
    rows = []
    for label, jobs in sweep.settings().items():
        ok = [j for j in jobs if j.ok]
        grp = _paper_group(sweep, label)
        soc0 = mean_ci([j.config.get("trainer.eval_initial_soc") or j.initial_soc for j in ok], level)
        row = [label, grp or "-", f"{soc0.mean:.3g}" if soc0.n else "-"]
        for c in cycles:
            row += [format_ci(mean_ci([j.indicator("gap", c) for j in ok], level), 3),
                    format_ci(mean_ci([j.indicator("soc_end", c) for j in ok], level), 3),
                    format_ci(mean_ci([j.indicator("soc_error", c) for j in ok], level), 3),
                    format_ci(mean_ci([j.indicator("fe_raw", c) for j in ok], level), 3),
                    format_ci(mean_ci([j.indicator("fe", c) for j in ok], level), 3)]
        p = paper.get(grp or "", (None, None))
        row += ["-" if p[0] is None else f"{p[0]:.3f}", "-" if p[1] is None else f"{p[1]:.3f}"]
        rows.append(row)
    head = [f"# {title}: end SoC and fuel economy per setting (sweep `{sweep.name}`)", "",
            f"Ours: deterministic policy after training, on the evaluation cycles, mean over finished seeds with the "
            f"{level:.0%} t interval; FE includes the engine starts' fuel (as compare and the train table). The paper's numbers are on its learning cycle (one run each).", ""]
    return "\n".join(head) + "\n" + markdown_table(cols, rows)


def _table7_md(sweep: Sweep, level: float, std_from: float) -> str:
    agents = sweep.agents
    rr = "env.relevance_ratio"
    paper_agent = {agents[0]: "A", agents[1]: "B"} if len(agents) == 2 else {}
    cols = ["setting", "agent", "average reward (all episodes)", f"std (episodes after the first {std_from:.0%})",
            "paper average", "paper std"]
    rows = []
    for label, jobs in sweep.settings().items():
        ok = [j for j in jobs if j.ok and j.curves]
        r = _setting_value(sweep, label, rr)
        for a in agents:
            stats = [j.reward_stats(std_from)[a] for j in ok if a in j.curves]
            p = PAPER_TABLE7.get(round(r, 6), {}).get(paper_agent.get(a, ""), None) if math.isfinite(r) else None
            rows.append([label, a, format_ci(mean_ci([s[0] for s in stats], level), 5),
                         format_ci(mean_ci([s[1] for s in stats], level), 5),
                         "-" if p is None else f"{p[0]:.1f}", "-" if p is None else f"{p[1]:.3f}"])
    head = [f"# Table 7: average and standard deviation of the episode rewards (sweep `{sweep.name}`)", "",
            "Per job: the mean of the agent's episode rewards over all episodes and their standard deviation "
            f"(ddof 0) over the episodes after the first {std_from:.0%} (the paper: 40-200 of 200); then the mean "
            f"of these over seeds with its {level:.0%} t interval. Paper agents A/B are mapped to "
            f"{', '.join(f'{k}->{v}' for k, v in paper_agent.items()) or '(not two agents)'}.", ""]
    return "\n".join(head) + "\n" + markdown_table(cols, rows)


def _settings_md(sweep: Sweep, table: list[list[str]], verdicts: list[Verdict], level: float) -> str:
    cols, *rows = table
    lines = [f"# Settings of sweep `{sweep.name}`: mean and {level:.0%} t interval over seeds", "",
             "Only finished jobs count. CE: convergence episode of the total reward; a run that did not converge "
             "(column 'not converged') counts as its episode count, a lower bound. FE: raw and SoC-corrected fuel of the deterministic "
             "policy on each evaluation cycle with the engine starts' fuel (as compare and the train table), L/100 km. Rewards: per-job mean over all episodes and std after the "
             "first 20 %, then averaged over seeds.", "", markdown_table(cols, rows), "## Verdicts", ""]
    lines += [f"- {v.text}" for v in verdicts] or ["- (one setting only: nothing to compare)"]
    if sweep.drift_note():
        lines += ["", f"**{sweep.drift_note()}**"]
    return "\n".join(lines) + "\n"


def _trace_cycle(sweep: Sweep) -> str | None:
    return "wltc" if "wltc" in sweep.eval_cycles else (sweep.eval_cycles[0] if sweep.eval_cycles else None)


def _soc_trace_figure(sweep: Sweep, path: Path) -> Path | None:
    """SoC traces of the sweep's best and worst finished job on WLTC (else its first test cycle),
    ranked by the same-SoC gap to DP (by corrected fuel where no gap was logged), beside DP's."""
    from phev_marl.train.rundir import checkpoint_path

    cycle = _trace_cycle(sweep)
    ok = [j for j in sweep.ok_jobs if cycle is not None and cycle in j.eval
          and checkpoint_path(sweep.sweep_dir / j.path).is_file()]  # a policy to drive (not in synthetic sweeps)
    if not ok:
        return None
    ind = "gap" if all(math.isfinite(j.indicator("gap", cycle)) for j in ok) else "fe"
    ranked = sorted(ok, key=lambda j: (j.indicator(ind, cycle), j.path))
    from phev_marl.control.dp import solve_dp  # the trained policies and the DP: only for this figure
    from phev_marl.sim import simulate
    from phev_marl.train.policy import load_controller

    traces: dict[str, tuple[Any, Any]] = {}
    unit = "%" if ind == "gap" else "L/100 km"
    soc0 = float("nan")
    for tag, job in (("best", ranked[0]), ("worst", ranked[-1])):
        if tag == "worst" and job is ranked[0]:
            break
        soc0 = float(job.config.get("trainer.eval_initial_soc") or job.initial_soc)
        res = simulate(load_controller(sweep.sweep_dir / job.path), cycle, soc0)
        label = (f"{tag}: {job.setting or 'job'} seed {job.seed} ({'gap' if ind == 'gap' else 'FE'} "
                 f"{job.indicator(ind, cycle):.1f} {unit}, end SoC {res.summary['soc_end']:.3f})")
        traces[label] = _timed(res.trace["soc"])
    traces["DP optimum"] = _timed(solve_dp(cycle, soc0).result.trace["soc"])
    return plot_soc_traces(traces, path, f"{sweep.name}: SoC on {cycle} from {soc0:.2f}, best and worst seed "
                                         f"by the {'same-SoC gap to DP' if ind == 'gap' else 'corrected fuel'}")


def _timed(soc: Any) -> tuple[Any, Any]:
    """``(end time of each 1 s step, SoC after it)``."""
    import numpy as np

    return np.arange(1, len(soc) + 1, dtype=float), soc


# -- the report ---------------------------------------------------------------------------------------


def _sweep_report(sweep: Sweep, out: Path, *, level: float, std_from: float, fe_cycle: str | None,
                  figures: bool) -> tuple[list[Path], list[Verdict], Any]:
    files = write_job_table(sweep, out, std_from)
    csv_cols, raw_rows, md_table = _settings_table(sweep, level, std_from)
    write_text(out / "settings.csv", csv_text(csv_cols, raw_rows))
    verdicts = _verdicts(sweep, level, fe_cycle)
    write_text(out / "settings.md", _settings_md(sweep, md_table, verdicts, level))
    write_text(out / "soc_fuel.md", _soc_fuel_md(sweep, level))
    write_text(out / "table7_rewards.md", _table7_md(sweep, level, std_from))
    files += [out / "settings.csv", out / "settings.md", out / "soc_fuel.md", out / "table7_rewards.md"]
    sens = None
    if sweep.varied_params() and len(sweep.setting_params(sweep.varied_params())) >= 2:
        sens = group_sensitivity(sweep, fe_cycle=fe_cycle, level=level)
        write_text(out / "sensitivity.md", table6_markdown([sens], level))
        files.append(out / "sensitivity.md")
    if figures:
        for p in (plot_rewards_by_setting(sweep, out / "rewards_by_setting.png", level),
                  plot_indicators(sweep, out / "indicators.png", fe_cycle, level),
                  plot_agent_curves(sweep, out / "agent_curves.png", level=level)):
            if p is not None:
                files.append(p)
        p = _soc_trace_figure(sweep, out / "soc_traces.png")
        if p is not None:
            files.append(p)
        if "env.relevance_ratio" in sweep.varied_params():
            subset = [lab for lab in sweep.settings()
                      if any(abs(_setting_value(sweep, lab, "env.relevance_ratio") - r) < 1e-9 for r in FIG11_RATIOS)]
            p = plot_agent_curves(sweep, out / "fig11_agent_curves.png", settings=subset, level=level)
            if p is not None:
                files.append(p)
    return files, verdicts, sens


def build_report(sweep_dirs: Sequence[str | Path], out: str | Path | None = None, *, fe_cycle: str | None = None,
                 ce_window: int | None = None, ce_band: float | None = None, level: float = 0.95,
                 std_from: float = DEFAULT_STD_FROM, figures: bool = True) -> Report:
    """Read each sweep and write its tables, verdicts and figures (see the module docstring).

    Args:
        sweep_dirs: one or more ``hydra.sweep.dir``.
        out: output folder (default ``<sweep_dir>/report`` for one sweep, ``report`` for several).
        fe_cycle: evaluation cycle of FE (default: each sweep's first evaluation cycle).
        ce_window: CE moving-average window (default: each job's ``trainer.convergence_window``).
        ce_band: CE relative band (default: each job's ``trainer.convergence_band``).
        level: confidence level of every interval.
        std_from: fraction of episodes skipped before the reward std.
        figures: write the PNGs.

    Returns:
        A :class:`Report`.

    Raises:
        ValueError: for a missing sweep directory, a bad option, an ``fe_cycle`` that a sweep did not
            evaluate, or an output folder that cannot be made; raised before anything is written.
    """
    if not sweep_dirs:
        raise ValueError("no sweep directory given; pass sweep_dir=multirun/<run_name>/<date>.")
    if not 0.0 <= std_from < 1.0:
        raise ValueError(f"std_from must be a fraction in [0, 1), got {std_from!r}; e.g. 0.2 skips the first 20 %.")
    sweeps = [read_sweep(d, ce_window=ce_window, ce_band=ce_band) for d in sweep_dirs]
    if fe_cycle is not None:  # checked on every sweep before anything is written
        for sweep in sweeps:
            if fe_cycle not in sweep.eval_cycles:
                have = ", ".join(sweep.eval_cycles) or "none (no job reached its first evaluation)"
                raise ValueError(f"fe_cycle={fe_cycle!r} is not an evaluation cycle of sweep {str(sweep.sweep_dir)!r}; "
                                 f"its evaluation cycles: {have}. Pick one of them or leave fe_cycle out.")
    single = len(sweeps) == 1
    out_dir = Path(out) if out is not None else (sweeps[0].sweep_dir / "report" if single else Path("report"))
    check_output(out_dir, "out", folder=True,  # before any work: writable, not a job's own files
                 protected=[f for sw in sweeps for j in sw.jobs if j.path for f in run_files(sw.sweep_dir / j.path)])
    report = Report(sweeps=sweeps, out=out_dir)
    used: dict[str, int] = {}
    groups = []
    index = ["# Report", ""]
    for sweep in sweeps:
        name = sweep.name
        used[name] = used.get(name, 0) + 1
        sub = name if used[name] == 1 else f"{name}_{used[name]}"
        sdir = out_dir if single else out_dir / sub
        files, verdicts, sens = _sweep_report(sweep, sdir, level=level, std_from=std_from, fe_cycle=fe_cycle,
                                              figures=figures)
        report.files += files
        report.verdicts[sub] = verdicts
        if sens is not None:
            groups.append(sens)
        counts = ", ".join(f"{sum(j.status == s for j in sweep.jobs)} {s}" for s in STATUSES)
        ok = sweep.ok_jobs
        eps = sum(j.episodes or 0 for j in ok)
        ct = sum(j.computation_time_s for j in ok if math.isfinite(j.computation_time_s))
        index += [f"## `{sub}`", "",
                  f"- sweep: `{sweep.sweep_dir.name}` ({len(sweep.jobs)} jobs: {counts}); swept: "
                  f"{', '.join(sweep.swept_keys) or 'seed only'}",
                  f"- finished episodes: {eps}; summed job CT: {ct:.1f} s"
                  + (f"; {ct / eps:.2f} s per episode" if eps else ""),
                  f"- files: " + ", ".join(f"`{p.relative_to(out_dir).as_posix()}`" for p in files)]
        if sweep.drift_note():
            index.append(f"- **{sweep.drift_note()}**")
        index += [f"- verdict: {v.text}" for v in verdicts]
        index.append("")
    if groups:
        write_text(out_dir / "table6.md", table6_markdown(groups, level))
        report.files.append(out_dir / "table6.md")
        index += ["## Table 6", "", "`table6.md`"]
        if figures:
            p = plot_sensitivity(groups, out_dir / "table6.png", PAPER_TABLE6)
            if p is not None:
                report.files.append(p)
                index.append("`table6.png`")
        index.append("")
    write_text(out_dir / "report.md", "\n".join(index))
    report.files.append(out_dir / "report.md")
    report.files = sorted(set(report.files))
    return report


def report_main(argv: Sequence[str]) -> int:
    """Run ``phev-marl report key=value ...``; return the exit code.

    Returns:
        0 when the report was written (failed jobs are listed in it), 2 for a bad argument or sweep
        directory (the message says what to pass).
    """
    try:
        args = _parse(list(argv))
        level = _number(args, "level", float, 0, 1, 0.95)
        std_from = as_float("std_from", args["std_from"]) if "std_from" in args else DEFAULT_STD_FROM
        ce_window = _number(args, "ce_window", int, 1, None, None)
        ce_band = _number(args, "ce_band", float, 0, None, None)
        figures = as_bool("figures", args.get("figures", "true"))
        dirs = [d for d in args["sweep_dir"].split(",") if d]
        report = build_report(dirs, args.get("out"), fe_cycle=args.get("fe_cycle"), ce_window=ce_window,
                              ce_band=ce_band, level=level, std_from=std_from, figures=figures)
    except ValueError as exc:
        print(f"phev-marl report: {exc}", file=sys.stderr)
        return 2
    for sweep in report.sweeps:
        if sweep.drift_note():
            print(f"{sweep.name}: {sweep.drift_note()}", file=sys.stderr)
        bad = [j for j in sweep.jobs if not j.ok]
        print(f"{sweep.name}: {len(sweep.jobs)} jobs, {len(sweep.jobs) - len(bad)} ok"
              + (f"; not counted: " + ", ".join(f"#{j.job} {j.status}" for j in bad) if bad else ""))
    for name, verdicts in report.verdicts.items():
        for v in verdicts:
            print(f"  [{name}] {v.text}")
    print(f"report: {report.out / 'report.md'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(report_main(sys.argv[1:]))
