"""Read a Hydra multirun directory of ``phev-marl train`` into one row per job.

A sweep directory (``hydra.sweep.dir``) holds ``multirun.yaml`` and one run directory per job
(``hydra.sweep.subdir``, by default the job number). Each run directory written by the trainer
(``phev_marl/train/trainer.py``) holds::

    config.yaml            the resolved config (seed, trainer.episodes, convergence window/band ...)
    .hydra/overrides.yaml  the job's overrides;  .hydra/hydra.yaml  Hydra's config (hydra.job.num)
    tb/                    TensorBoard events: train/reward/<agent> per episode, eval/<cycle>/<metric>
    metrics.json           computation_time_s, episodes, convergence_episode, eval, history

The expected jobs are rebuilt from ``multirun.yaml`` with Hydra's own basic-sweeper split (sweeper
params of an ``experiment=`` preset first, then the command-line overrides), so a job that left no
directory at all (a rejected config, or a multirun that stopped before reaching it) is still listed.

Job status:

* ``ok``: ``metrics.json`` reports ``trainer.episodes`` finished episodes.
* ``unfinished``: ``metrics.json`` exists with fewer episodes (killed, still running, or raised
  during training); its partial curves are shown but it is left out of every statistic.
* ``failed``: the run directory exists but has no ``metrics.json`` (the job raised before its first
  evaluation), or ``metrics.json`` says ``"status": "failed"``.
* ``rejected``: expected from ``multirun.yaml``, no run directory, and listed in the sweep's
  ``rejected.json`` (its config failed validation before any work; the reason is the error).
* ``missing``: expected from ``multirun.yaml`` but no run directory and not rejected.

Learning curves are read from the TensorBoard event files (``train/reward/<agent>``, the robust
record: flushed every episode, de-duplicated on resume), falling back to ``metrics.json``
``history`` when a job ran with ``logger=none``.

Example:
    >>> sweep = read_sweep("multirun/relevance_ratio/2026-12-13_17-00-00")  # doctest: +SKIP
    >>> [j.status for j in sweep.jobs]  # doctest: +SKIP
    ['ok', 'ok', 'failed']
    >>> write_job_table(sweep, "report")  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from phev_marl._io import write_text_if_changed as write_text  # re-exported: the report writes through it
from phev_marl.sim.metrics import REPORTED_FUEL
from phev_marl.train.convergence import DEFAULT_BAND, DEFAULT_WINDOW, convergence_episode
from phev_marl.train.rundir import METRICS_FILE, REJECTED_FILE, load_yaml, read_run

__all__ = [
    "JobResult",
    "Sweep",
    "STATUSES",
    "read_sweep",
    "read_curves",
    "expected_jobs",
    "job_rows",
    "write_job_table",
    "write_text",
    "csv_text",
    "markdown_table",
    "DEFAULT_STD_FROM",
]

STATUSES: tuple[str, ...] = ("ok", "unfinished", "failed", "rejected", "missing")
"""Job states, see the module docstring."""

DEFAULT_STD_FROM: float = 0.2
"""Reward standard deviations are taken over the episodes after this fraction of the run (the
paper's Table 7 uses episodes 40-200 of 200, i.e. it drops the first 20 %)."""

REWARD_TAG_PREFIX = "train/reward/"
"""TensorBoard tag prefix of the per-agent episode rewards written by the trainer."""

_NOT_PARAMS = ("seed", "run_name")


# -- small helpers -----------------------------------------------------------------------------------


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = d
    return out


def _key_of(override: str) -> str:
    key = override.split("=", 1)[0]
    return key.lstrip("+~")


def _value_of(override: str) -> str:
    return override.split("=", 1)[1] if "=" in override else ""


def _f(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


# -- expected jobs ----------------------------------------------------------------------------------


def expected_jobs(multirun_yaml: str | Path) -> list[list[str]]:
    """The job override lists of a multirun, in job-number order, rebuilt from ``multirun.yaml``.

    Uses Hydra's basic-sweeper split: ``hydra.sweeper.params`` (an ``experiment=`` preset) first,
    then ``hydra.overrides.task`` (the command line, which wins for a key given in both).

    Raises:
        ValueError: when the file is missing or is not a Hydra ``multirun.yaml``.

    Example:
        >>> expected_jobs("multirun/x/multirun.yaml")  # doctest: +SKIP
        [['trainer=smoke', 'env.relevance_ratio=0'], ['trainer=smoke', 'env.relevance_ratio=0.2']]
    """
    path = Path(multirun_yaml)
    if not path.is_file():
        raise ValueError(f"{path} does not exist; expected the multirun.yaml that Hydra writes in hydra.sweep.dir.")
    data = load_yaml(path)
    if not isinstance(data, dict) or "hydra" not in data:
        raise ValueError(f"{path} is not a Hydra multirun.yaml (no top-level 'hydra' key).")
    hydra = data["hydra"] or {}
    params = ((hydra.get("sweeper") or {}).get("params")) or {}
    task = list(((hydra.get("overrides") or {}).get("task")) or [])
    args = [f"{k}={v}" for k, v in params.items()] + [str(t) for t in task]
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

        batches = BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(args), None)
        return [list(job) for job in batches[0]] if batches else []
    except ImportError:  # pragma: no cover - Hydra internals moved: plain cartesian product
        import itertools

        axes: dict[str, list[str]] = {}
        for ov in OverridesParser.create().parse_overrides(args):
            key = ov.get_key_element()
            axes[key] = ([f"{key}={v}" for v in ov.sweep_string_iterator()] if ov.is_sweep_override()
                         else [f"{key}={ov.get_value_element_as_str()}"])
        return [list(p) for p in itertools.product(*axes.values())]


# -- one job ----------------------------------------------------------------------------------------


@dataclass
class JobResult:
    """One job of a sweep.

    Attributes:
        job: Hydra job number (``None`` when not known).
        path: run directory relative to the sweep directory (``""`` for a missing job).
        status: one of :data:`STATUSES`.
        reason: why a job is not ``ok`` (empty when it is).
        overrides: the job's Hydra overrides.
        setting: the swept values other than the seed, e.g. ``"env.relevance_ratio=0.2"``.
        seed: the job's seed.
        episodes: episodes finished; ``episodes_target``: ``trainer.episodes``.
        computation_time_s: CT, training wall time including evaluations (``metrics.json``).
        ce: convergence episode from the logged total-reward curve (None: not converged).
        ce_trainer: the trainer's own ``convergence_episode`` (for comparison).
        eval: final evaluation, ``{cycle: {metric: value}}`` (``metrics.json``: the trainer's SUMMARY_KEYS).
        gap: the kept policy's same-SoC gap to DP per test cycle, % (``metrics.json``
            ``gap_to_dp_same_soc_pct``; empty for a run trained with ``trainer.compare_baselines=false``).
        curves: per-agent episode rewards, ``{agent: array}``, episode 1 first.
        curve_source: ``"tensorboard"``, ``"metrics.json"`` or ``""``.
        config: the flattened resolved config (``{"agent.actor_lr": 1e-4, ...}``).
    """

    job: int | None
    path: str
    status: str
    reason: str = ""
    overrides: tuple[str, ...] = ()
    setting: str = ""
    seed: int | None = None
    episodes: int | None = None
    episodes_target: int | None = None
    computation_time_s: float = float("nan")
    ce: int | None = None
    ce_trainer: int | None = None
    eval: dict[str, dict[str, float]] = field(default_factory=dict)
    gap: dict[str, float] = field(default_factory=dict)
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    curve_source: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    initial_soc: float = float("nan")

    @property
    def ok(self) -> bool:
        """True for a finished job (the only ones that enter statistics)."""
        return self.status == "ok"

    @property
    def total_curve(self) -> np.ndarray:
        """Sum of the agents' episode rewards (the curve CE is computed on)."""
        if not self.curves:
            return np.empty(0)
        n = min(c.size for c in self.curves.values())
        return np.sum([c[:n] for c in self.curves.values()], axis=0)

    def reward_stats(self, std_from: float = DEFAULT_STD_FROM) -> dict[str, tuple[float, float]]:
        """``{agent | "total": (mean over all episodes, std over the episodes after std_from)}``.

        The std uses ``ddof=0`` over episodes ``floor(std_from * N) + 1 .. N`` (Table 7's 40-200 of 200).
        """
        out: dict[str, tuple[float, float]] = {}
        items = list(self.curves.items()) + ([("total", self.total_curve)] if self.curves else [])
        for name, c in items:
            if c.size == 0:
                out[name] = (float("nan"), float("nan"))
                continue
            tail = c[int(math.floor(std_from * c.size)):]
            out[name] = (float(c.mean()), float(tail.std()) if tail.size else float("nan"))
        return out

    def indicator(self, name: str, cycle: str | None = None) -> float:
        """One number of the job: ``ct``, ``ce``, ``fe``, ``fe_raw``, ``gap``, ``soc_end``, ``soc_error``.

        ``fe`` is the SoC-corrected fuel on ``cycle`` and ``fe_raw`` the raw one, both with the engine
        starts' fuel (:data:`~phev_marl.sim.metrics.REPORTED_FUEL`, as ``compare`` and the trainer's
        table), ``gap`` the same-SoC gap to DP there (%); a non-converged CE counts as the number of
        episodes (censored: "at least"). NaN when the job is not ``ok`` or the value is absent (a
        ``metrics.json`` without ``fuel_total_*`` has no fuel with starts: retrain or re-evaluate it).
        """
        if not self.ok:
            return float("nan")
        if name == "ct":
            return self.computation_time_s
        if name == "gap":
            return _f(self.gap.get(cycle)) if cycle is not None else float("nan")
        if name == "ce":
            if self.ce is not None:
                return float(self.ce)
            return float(self.episodes) if self.episodes else float("nan")
        metric = {"fe": REPORTED_FUEL["fuel_corrected_l_per_100km"], "fe_raw": REPORTED_FUEL["fuel_l_per_100km"],
                  "soc_end": "soc_end", "soc_error": "soc_error_pct"}.get(name)
        if metric is None:
            raise ValueError(f"unknown indicator {name!r}; expected one of ct, ce, fe, fe_raw, gap, soc_end, "
                             "soc_error.")
        if cycle is None or cycle not in self.eval:
            return float("nan")
        return _f(self.eval[cycle].get(metric))


def read_curves(run_dir: str | Path, log_dir: str = "tb") -> dict[str, np.ndarray]:
    """Per-agent episode rewards from a run's TensorBoard event files (``train/reward/<agent>``).

    Every events file under ``<run_dir>/<log_dir>`` is read; a step logged twice (a resumed run)
    keeps its latest value. Steps are episodes; the curve is ordered by episode.

    Returns:
        ``{agent: rewards}`` sorted by agent name; empty when there are no event files.
    """
    root = Path(run_dir) / log_dir
    if not root.is_dir():
        return {}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[str, dict[int, tuple[float, float]]] = {}
    for f in sorted(root.rglob("events.out.tfevents.*")):
        ea = EventAccumulator(str(f), size_guidance={"scalars": 0, "images": 1, "histograms": 1, "tensors": 1})
        ea.Reload()
        for tag in ea.Tags().get("scalars", []):
            if not tag.startswith(REWARD_TAG_PREFIX):
                continue
            agent = tag[len(REWARD_TAG_PREFIX):]
            if agent == "total" or "/" in agent:
                continue
            d = points.setdefault(agent, {})
            for ev in ea.Scalars(tag):
                if ev.step not in d or ev.wall_time >= d[ev.step][0]:
                    d[ev.step] = (ev.wall_time, ev.value)
    return {a: np.array([v for _, (_, v) in sorted(d.items())], dtype=float) for a, d in sorted(points.items())}


def _curves_from_history(history: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    agents: list[str] = []
    for h in history:
        for a in (h.get("reward") or {}):
            if a not in agents:
                agents.append(a)
    return {a: np.array([_f((h.get("reward") or {}).get(a)) for h in history]) for a in sorted(agents)}


def _read_job(run_dir: Path, sweep_dir: Path, ce_window: int | None, ce_band: float | None) -> JobResult:
    rel = run_dir.relative_to(sweep_dir).as_posix()
    overrides: tuple[str, ...] = ()
    ov_file = run_dir / ".hydra" / "overrides.yaml"
    if ov_file.is_file():
        overrides = tuple(str(o) for o in (load_yaml(ov_file) or []))
    job_num: int | None = None
    hy_file = run_dir / ".hydra" / "hydra.yaml"
    if hy_file.is_file():
        try:
            num = ((load_yaml(hy_file) or {}).get("hydra", {}).get("job", {}) or {}).get("num")
            job_num = int(num) if num is not None and str(num).lstrip("-").isdigit() else None
        except Exception:  # noqa: BLE001 - an unreadable hydra.yaml only loses the job number
            job_num = None
    if job_num is None and run_dir.name.isdigit():
        job_num = int(run_dir.name)
    run = read_run(run_dir)  # the one reader and status rule of a run directory (phev_marl.train.rundir)
    config = _flatten(run.config)
    metrics = run.metrics
    seed = config.get("seed")
    job = JobResult(job=job_num, path=rel, status=run.status, overrides=overrides,
                    seed=int(seed) if isinstance(seed, int) else None, config=config,
                    initial_soc=_f(config.get("env.initial_soc")))
    job.episodes_target = run.episodes_target
    job.reason = run.reason
    if not metrics and run.status == "failed" and not (run_dir / METRICS_FILE).is_file():
        job.reason += " (see the multirun's stderr)"
    elif not metrics:
        return job  # metrics.json unreadable
    if metrics:
        job.episodes = run.episodes
        job.computation_time_s = _f(metrics.get("computation_time_s"))
        ce_t = metrics.get("convergence_episode")
        job.ce_trainer = int(ce_t) if isinstance(ce_t, int) else None
        job.eval = {str(c): {str(k): _f(v) for k, v in (m or {}).items()} for c, m in (metrics.get("eval") or {}).items()}
        job.gap = {str(c): _f(v) for c, v in (metrics.get("gap_to_dp_same_soc_pct") or {}).items()}
    log_dir = str(config.get("logger.log_dir") or "tb")
    curves = read_curves(run_dir, log_dir) if config.get("logger.backend", "tensorboard") != "none" else {}
    if curves:
        job.curve_source = "tensorboard"
    elif metrics.get("history"):
        curves = _curves_from_history(metrics["history"])
        job.curve_source = "metrics.json"
    job.curves = curves
    if job.episodes is not None and curves:
        # events logged after the last metrics.json write (a kill in between) are not counted
        job.curves = {a: c[: job.episodes] for a, c in curves.items()}
    window = int(ce_window if ce_window is not None else config.get("trainer.convergence_window") or DEFAULT_WINDOW)
    band = float(ce_band if ce_band is not None else config.get("trainer.convergence_band") or DEFAULT_BAND)
    total = job.total_curve
    if total.size and np.all(np.isfinite(total)):
        job.ce = convergence_episode(total, window, band).episode
    return job


# -- the sweep --------------------------------------------------------------------------------------


@dataclass
class Sweep:
    """All jobs of one multirun.

    Attributes:
        sweep_dir: the multirun directory.
        name: the study name (``run_name`` of its jobs, else the directory name).
        jobs: one :class:`JobResult` per job, in job-number order (unnumbered jobs last, by path).
        swept_keys: override keys with more than one value, other than ``seed``.
        ce_window: the CE window override given to :func:`read_sweep` (None: each job's own).
        ce_band: the CE band override (None: each job's own).
    """

    sweep_dir: Path
    name: str
    jobs: list[JobResult]
    swept_keys: tuple[str, ...]
    ce_window: int | None = None
    ce_band: float | None = None

    @property
    def ok_jobs(self) -> list[JobResult]:
        """The finished jobs."""
        return [j for j in self.jobs if j.ok]

    @property
    def agents(self) -> tuple[str, ...]:
        """Agent names found in any job's curves, sorted."""
        names: set[str] = set()
        for j in self.jobs:
            names.update(j.curves)
        return tuple(sorted(names))

    @property
    def eval_cycles(self) -> tuple[str, ...]:
        """Evaluation cycles, in the order of ``trainer.eval_cycles`` of the first job that has them."""
        seen: list[str] = []
        for j in self.jobs:
            for c in j.eval:
                if c not in seen:
                    seen.append(c)
        return tuple(seen)

    def settings(self) -> dict[str, list[JobResult]]:
        """Jobs grouped by setting (all seeds of one setting together), in first-job order."""
        out: dict[str, list[JobResult]] = {}
        for j in self.jobs:
            out.setdefault(j.setting, []).append(j)
        return out

    def _varied_keys(self) -> tuple[list[str], list[str]]:
        """(keys constant within every setting but not across them, keys that vary within a setting)."""
        cfgs = [j.config for j in self.jobs if j.config]
        if not cfgs:
            return [], []
        keys = sorted(set().union(*cfgs))
        by_setting: dict[str, list[dict[str, Any]]] = {}
        for j in self.jobs:
            if j.config:
                by_setting.setdefault(j.setting, []).append(j.config)
        params, drift = [], []
        for k in keys:
            if k in _NOT_PARAMS or k.startswith("hydra"):
                continue
            if len({repr(c.get(k)) for c in cfgs}) < 2:
                continue
            if any(len({repr(c.get(k)) for c in group}) > 1 for group in by_setting.values()):
                drift.append(k)
            else:
                params.append(k)
        return params, drift

    def varied_params(self) -> tuple[str, ...]:
        """Numeric config keys that differ between settings and are constant within each (the study's parameters)."""
        params, _ = self._varied_keys()
        cfgs = [j.config for j in self.jobs if j.config]
        return tuple(k for k in params
                     if all(isinstance(c.get(k), (int, float)) and not isinstance(c.get(k), bool) for c in cfgs))

    def drift_keys(self) -> tuple[str, ...]:
        """Config keys that differ between jobs of the same setting (other than the seed).

        Such a key was not swept: the code or ``conf/`` changed while the sweep ran (or jobs of two
        sweeps were mixed), and the jobs of one setting are then not replicates of each other.
        """
        return tuple(self._varied_keys()[1])

    def drift_note(self) -> str:
        """A warning sentence listing the drifting keys and their values per job ("" when none)."""
        keys = self.drift_keys()
        if not keys:
            return ""
        parts = []
        for k in keys:
            vals: dict[str, list[str]] = {}
            for j in self.jobs:
                if j.config:
                    vals.setdefault(repr(j.config.get(k)), []).append(str(j.job))
            parts.append(f"{k} (" + "; ".join(f"{v} in jobs {','.join(js)}" for v, js in vals.items()) + ")")
        return ("WARNING: config drift - these keys differ between jobs of the same setting although they were "
                "not swept (conf/ or the code changed while the sweep ran): " + "; ".join(parts) +
                ". Seeds of one setting are not replicates; rerun the sweep.")

    def setting_params(self, keys: Sequence[str]) -> dict[str, list[float]]:
        """``{setting: [value of each key]}`` from the first job of each setting that has a config."""
        out: dict[str, list[float]] = {}
        for label, jobs in self.settings().items():
            for j in jobs:
                if j.config and all(k in j.config for k in keys):
                    out[label] = [float(j.config[k]) for k in keys]
                    break
        return out


def _find_run_dirs(sweep_dir: Path, max_depth: int = 3) -> list[Path]:
    found: list[Path] = []

    def walk(d: Path, depth: int) -> None:
        try:
            children = sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith("."))
        except OSError:
            return
        for c in children:
            if (c / ".hydra" / "overrides.yaml").is_file() or (c / "metrics.json").is_file() or (c / "config.yaml").is_file():
                found.append(c)
            elif depth < max_depth:
                walk(c, depth + 1)

    walk(sweep_dir, 1)
    return found


def _swept_keys(override_lists: Iterable[Sequence[str]]) -> tuple[str, ...]:
    values: dict[str, set[str]] = {}
    order: list[str] = []
    for ovs in override_lists:
        for o in ovs:
            k = _key_of(o)
            if k not in values:
                values[k] = set()
                order.append(k)
            values[k].add(_value_of(o))
    return tuple(k for k in order if len(values[k]) > 1 and k != "seed")


def _setting_label(overrides: Sequence[str], swept: Sequence[str]) -> str:
    by_key = {_key_of(o): _value_of(o) for o in overrides}
    parts = [f"{k}={by_key[k]}" for k in swept if k in by_key]
    return ",".join(parts) if parts else "all"


def read_sweep(sweep_dir: str | Path, ce_window: int | None = None, ce_band: float | None = None) -> Sweep:
    """Read every job of a Hydra multirun directory.

    Args:
        sweep_dir: ``hydra.sweep.dir`` of a ``phev-marl train -m ...`` run.
        ce_window: moving-average window for CE; None uses each job's ``trainer.convergence_window``.
        ce_band: relative band for CE; None uses each job's ``trainer.convergence_band``.

    Returns:
        A :class:`Sweep` with one :class:`JobResult` per job, failed and missing ones included.

    Raises:
        ValueError: when ``sweep_dir`` is not a directory or holds neither ``multirun.yaml`` nor
            any run directory.
    """
    root = Path(sweep_dir)
    if not root.is_dir():
        raise ValueError(f"sweep_dir {str(root)!r} is not a directory; pass the hydra.sweep.dir of a multirun, "
                         "e.g. sweep_dir=multirun/relevance_ratio/2026-12-13_17-00-00.")
    root = root.resolve()
    expected: list[list[str]] = []
    if (root / "multirun.yaml").is_file():
        expected = expected_jobs(root / "multirun.yaml")
    run_dirs = _find_run_dirs(root)
    if not expected and not run_dirs:
        raise ValueError(f"{root} holds neither multirun.yaml nor any run directory (.hydra/overrides.yaml, "
                         "config.yaml or metrics.json); is it the hydra.sweep.dir of a multirun?")
    jobs = [_read_job(d, root, ce_window, ce_band) for d in run_dirs]
    by_num = {j.job: j for j in jobs if j.job is not None}
    rejected: dict[int, str] = {}
    try:  # the jobs `phev-marl train -m` rejected before any work, with their errors
        for entry in json.loads((root / REJECTED_FILE).read_text()):
            rejected[int(entry["job"])] = str(entry.get("error", ""))
    except (OSError, ValueError, TypeError, KeyError):
        pass
    for num, ovs in enumerate(expected):
        if num in by_num:
            if not by_num[num].overrides:
                by_num[num].overrides = tuple(ovs)
            continue
        seed = next((_value_of(o) for o in ovs if _key_of(o) == "seed"), None)
        if num in rejected:
            status, reason = "rejected", f"the config was rejected before any work: {rejected[num]}"
        else:
            status, reason = "missing", "no run directory: the multirun stopped before this job (see its stderr)"
        jobs.append(JobResult(job=num, path="", status=status, overrides=tuple(ovs),
                              seed=int(seed) if seed is not None and seed.isdigit() else None, reason=reason))
    swept = _swept_keys(expected or [j.overrides for j in jobs])
    for j in jobs:
        j.setting = _setting_label(j.overrides, swept)
    jobs.sort(key=lambda j: (j.job is None, j.job if j.job is not None else 0, j.path))
    names = sorted({str(j.config.get("run_name")) for j in jobs if j.config.get("run_name")})
    name = names[0] if len(names) == 1 else root.name
    return Sweep(sweep_dir=root, name=name, jobs=jobs, swept_keys=swept, ce_window=ce_window, ce_band=ce_band)


# -- the job table -----------------------------------------------------------------------------------

# The fuel columns include the engine starts' fuel, as every other table (REPORTED_FUEL).
_EVAL_COLUMNS = (("fe", REPORTED_FUEL["fuel_l_per_100km"], "l_per_100km"),
                 ("fe_corr", REPORTED_FUEL["fuel_corrected_l_per_100km"], "l_per_100km"),
                 ("soc_end", "soc_end", ""), ("soc_error", "soc_error_pct", "pct"))


def _num(x: Any, digits: int = 6) -> str:
    if x is None:
        return ""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    v = _f(x)
    if not math.isfinite(v):
        return "" if math.isnan(v) else str(v)
    return f"{v:.{digits}g}"


def job_rows(sweep: Sweep, std_from: float = DEFAULT_STD_FROM) -> tuple[list[str], list[list[Any]]]:
    """The job table: column names and one row of raw values per job.

    Columns: job, status, setting, seed, overrides, episodes, ct_s, ce, ce_trainer, for each
    evaluation cycle ``fe_<c>_l_per_100km``, ``fe_corr_<c>_l_per_100km``, ``soc_end_<c>``,
    ``soc_error_<c>_pct``, for each agent and the total ``reward_mean_<a>``, ``reward_std_<a>``,
    then reason and path.
    """
    cycles, agents = sweep.eval_cycles, sweep.agents
    cols = ["job", "status", "setting", "seed", "overrides", "episodes", "ct_s", "ce", "ce_trainer"]
    for c in cycles:
        cols += [f"{short}_{c}" + (f"_{unit}" if unit else "") for short, _, unit in _EVAL_COLUMNS]
    for a in (*agents, "total"):
        cols += [f"reward_mean_{a}", f"reward_std_{a}"]
    cols += ["curve_source", "reason", "path"]
    rows: list[list[Any]] = []
    for j in sweep.jobs:
        row: list[Any] = [j.job, j.status, j.setting, j.seed, " ".join(j.overrides), j.episodes,
                          j.computation_time_s if j.episodes is not None else None, j.ce, j.ce_trainer]
        for c in cycles:
            m = j.eval.get(c, {})
            row += [m.get(key) for _, key, _ in _EVAL_COLUMNS]
        stats = j.reward_stats(std_from)
        for a in (*agents, "total"):
            row += list(stats.get(a, (None, None)))
        row += [j.curve_source, j.reason, j.path]
        rows.append(row)
    return cols, rows


def csv_text(cols: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_num(v) if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
                    else ("" if v is None else str(v)) for v in r])
    return buf.getvalue()


def markdown_table(cols: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 4) -> str:
    """A GitHub-flavoured Markdown table; numbers with ``digits`` significant digits, ``-`` for none."""

    def cell(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
            s = _num(v, digits)
            return s if s else "-"
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_job_table(sweep: Sweep, out_dir: str | Path, std_from: float = DEFAULT_STD_FROM) -> list[Path]:
    """Write ``jobs.csv`` and ``jobs.md`` into ``out_dir``; return their paths.

    Re-running on an unchanged sweep rewrites nothing (identical bytes, see :func:`write_text`).
    """
    out = Path(out_dir)
    cols, rows = job_rows(sweep, std_from)
    csv_path, md_path = out / "jobs.csv", out / "jobs.md"
    write_text(csv_path, csv_text(cols, rows))
    n = {s: sum(j.status == s for j in sweep.jobs) for s in STATUSES}
    md = [f"# Jobs of sweep `{sweep.name}`", "",
          f"{len(sweep.jobs)} jobs: " + ", ".join(f"{n[s]} {s}" for s in STATUSES) + ". "
          f"Swept: {', '.join(sweep.swept_keys) or '(nothing but the seed)'}. "
          f"Rewards: mean over all episodes, std over the episodes after the first {std_from:.0%}. "
          "CE: convergence episode of the total reward (docs/reproduction.md); `ce_trainer`: metrics.json.", ""]
    if sweep.drift_note():
        md += [f"**{sweep.drift_note()}**", ""]
    short_cols = [c for c in cols if c not in ("overrides", "reason", "path", "curve_source")]
    idx = [cols.index(c) for c in short_cols]
    md.append(markdown_table(short_cols, [[r[i] for i in idx] for r in rows]))
    bad = [j for j in sweep.jobs if not j.ok]
    if bad:
        md += ["", "## Jobs left out of the statistics", ""]
        md.append(markdown_table(["job", "status", "overrides", "reason"],
                                 [[j.job, j.status, " ".join(j.overrides), j.reason] for j in bad]))
    write_text(md_path, "\n".join(md))
    return [csv_path, md_path]
