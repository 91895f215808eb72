"""Reading a ``phev-marl train`` run directory: one reader and one check for every consumer.

``phev-marl evaluate``, ``phev-marl compare`` (:mod:`phev_marl.evaluation`) and ``phev-marl report``
(:mod:`phev_marl.analysis.sweep`) read a run through :func:`read_run` and judge it by one rule,
:func:`run_status`. Only the standard library and PyYAML are imported (no torch), so the report can
read runs on a machine without the training extras.

A run directory holds (:mod:`phev_marl.train.trainer`)::

    config.yaml            the resolved config (``agent.system``, ``trainer.episodes`` ...)
    .hydra/config.yaml     Hydra's copy (read when config.yaml is absent)
    metrics.json           ``status`` (running | done | failed | interrupted), ``episodes``, ...
    checkpoints/last.pt    the checkpoint

Example:
    >>> import tempfile
    >>> check_run_dir(tempfile.mkdtemp() + "/nowhere")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    ValueError: run directory '.../nowhere' does not exist; ...
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phev_marl._io import RunFileError
from phev_marl.train.lock import LOCK_FILE

__all__ = ["CHECKPOINT_DIR", "CHECKPOINT_NAME", "CONFIG_FILE", "METRICS_FILE", "REJECTED_FILE", "RunInfo",
           "check_run_dir",
           "checkpoint_path",
           "kept_run", "load_yaml", "read_run", "run_files", "run_status"]

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.json"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "last.pt"
HYDRA_DIR = ".hydra"
TB_DIR = "tb"
RUN_FILES: tuple[str, ...] = (CONFIG_FILE, METRICS_FILE, CHECKPOINT_DIR, LOCK_FILE, HYDRA_DIR, TB_DIR)
"""A run directory's own files and folders: only ``phev-marl train`` writes them; every other
sub-command refuses an ``out=`` that is or lies inside one (:func:`run_files`)."""
KEEP_IGNORED: tuple[str, ...] = ("trainer.keep_finished", "trainer.progress")
"""Config keys that may differ between a finished run and the job that keeps it (:func:`kept_run`):
they change neither the training nor its results."""
REJECTED_FILE = "rejected.json"
"""A sweep dir's list of jobs whose config was rejected before any work (no run dir is left):
``[{"job": int, "overrides": [str], "error": str}, ...]``, written by ``phev-marl train -m``."""


def checkpoint_path(run_dir: str | Path) -> Path:
    """Where a run keeps its latest checkpoint: ``<run_dir>/checkpoints/last.pt``."""
    return Path(run_dir) / CHECKPOINT_DIR / CHECKPOINT_NAME


def start_problem(run_dir: str | Path, resume: bool) -> str | None:
    """Why a training cannot start in ``run_dir`` with ``trainer.resume=resume``, from its files alone
    (a resume without ``checkpoints/last.pt``; a new run where one was trained), or None. The CLI asks
    before it loads torch, the trainer again before it writes anything."""
    run_dir = Path(run_dir)
    ckpt = checkpoint_path(run_dir)
    if resume and not ckpt.is_file():
        return (f"trainer.resume=true but {ckpt} does not exist; point hydra.run.dir at the run to continue, "
                "or drop trainer.resume.")
    if not resume and ckpt.is_file():
        return (f"{run_dir} already holds a run ({ckpt}); continue it with trainer.resume=true or pick a new "
                "hydra.run.dir.")
    return None


def run_files(run_dir: str | Path) -> list[Path]:
    """The paths of ``run_dir``'s own files and folders (:data:`RUN_FILES`), for
    :func:`phev_marl._io.check_output`'s ``protected``. ``<run_dir>/export/`` (``phev-marl export``'s
    default) and any other new name in the run directory stay free."""
    return [Path(run_dir) / name for name in RUN_FILES]


@dataclass
class RunInfo:
    """What a run directory says about itself.

    Attributes:
        path: the run directory.
        config: its resolved config, nested (``{}`` when neither config file exists).
        metrics: ``metrics.json`` (``{}`` when absent or unreadable).
        status: ``ok`` (all ``trainer.episodes`` trained), ``unfinished`` (fewer: killed, interrupted,
            still running, or raised during training) or ``failed`` (the trainer reports a failure, or
            there is no readable ``metrics.json``); see :func:`run_status`.
        reason: why the status is not ``ok`` (empty when it is).
        episodes: episodes trained (``metrics.json``), None without it.
        episodes_target: ``trainer.episodes`` of the config, None without it.
    """

    path: Path
    config: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    status: str = "failed"
    reason: str = ""
    episodes: int | None = None
    episodes_target: int | None = None

    @property
    def system(self) -> str | None:
        """``agent.system`` of the config (``multi``, ``single`` or ``joint``), None without it."""
        agent = self.config.get("agent")
        system = agent.get("system") if isinstance(agent, dict) else None
        return None if system is None else str(system)

    @property
    def checkpoint(self) -> Path:
        """Where the run keeps its latest checkpoint: ``<run_dir>/checkpoints/last.pt``."""
        return checkpoint_path(self.path)


def load_yaml(path: str | Path) -> Any:
    """A YAML file of a run directory, parsed safely (no Python objects).

    Raises:
        RunFileError: naming the file, when it is not valid YAML or holds Python tags (``!!python/...``).
    """
    import yaml  # PyYAML, a dependency of Hydra and OmegaConf; imported only when a run is read

    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RunFileError(f"{str(path)!r} is not a readable YAML file ({type(exc).__name__}: {first}); it is "
                           "damaged or not written by phev-marl. Restore it (the checkpoint keeps the run's config) "
                           "or retrain.") from None


def _kind(value: Any) -> str:
    return "null" if value is None else f"a {type(value).__name__}"


def run_status(metrics: dict[str, Any] | None, episodes_target: int | None) -> tuple[str, str]:
    """The one rule for a run's state: ``(status, reason)`` with status ``ok``, ``unfinished`` or ``failed``.

    * no ``metrics.json``: ``failed`` (the job raised before its first evaluation);
    * ``metrics.json`` says ``"status": "failed"``: ``failed``;
    * fewer episodes than ``trainer.episodes``: ``unfinished`` (killed, interrupted, still running, or
      raised during training);
    * otherwise ``ok``.
    """
    if not metrics:
        return "failed", "no metrics.json: the job raised before its first evaluation"
    if metrics.get("status") == "failed":
        return "failed", f"the trainer reports a failure: {metrics.get('error', 'no message')}"
    episodes = int(metrics.get("episodes") or 0)
    if episodes_target is not None and episodes < episodes_target:
        return "unfinished", (f"{episodes}/{episodes_target} episodes: killed, interrupted, still running, or "
                              "raised during training")
    return "ok", ""


def read_run(run_dir: str | Path) -> RunInfo:
    """Read a run directory's config and ``metrics.json`` and judge its state (:func:`run_status`).

    Missing files are not errors here (a sweep lists failed jobs too); :func:`check_run_dir` is the
    check for a run that is to be used.
    """
    path = Path(run_dir)
    info = RunInfo(path=path)
    cfg_file = path / CONFIG_FILE
    if not cfg_file.is_file():
        cfg_file = path / ".hydra" / "config.yaml"
    if cfg_file.is_file():
        try:
            cfg = load_yaml(cfg_file)
        except RunFileError as exc:
            info.status, info.reason = "failed", str(exc)
            return info
        if not isinstance(cfg, dict):
            info.status, info.reason = "failed", f"{cfg_file} holds {_kind(cfg)}, not a mapping of config keys"
            return info
        info.config = cfg
    trainer = info.config.get("trainer")
    target = trainer.get("episodes") if isinstance(trainer, dict) else None
    info.episodes_target = int(target) if isinstance(target, int) else None
    mfile = path / METRICS_FILE
    if mfile.is_file():
        try:
            metrics = json.loads(mfile.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            info.status, info.reason = "failed", f"metrics.json unreadable ({exc.__class__.__name__})"
            return info
        episodes = metrics.get("episodes", 0) if isinstance(metrics, dict) else None
        if not isinstance(metrics, dict) or not isinstance(episodes, (int, type(None))) or isinstance(episodes, bool):
            what = _kind(metrics) if not isinstance(metrics, dict) else f"episodes={episodes!r}"
            info.status, info.reason = "failed", f"metrics.json is damaged (holds {what}, not the trainer's object)"
            return info
        info.metrics = metrics
        info.episodes = int(episodes or 0)
    info.status, info.reason = run_status(info.metrics, info.episodes_target)
    return info


def _leaves(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d}
    out: dict[str, Any] = {}
    for key, value in d.items():
        out.update(_leaves(value, f"{prefix}{key}."))
    return out


def kept_run(run_dir: str | Path, config: dict[str, Any]) -> tuple[bool, list[str]]:
    """Whether ``run_dir`` holds a finished run (``metrics.json`` ``"status": "done"`` with all its
    episodes) of ``config`` (the resolved config as ``config.yaml`` holds it), which
    ``trainer.keep_finished=true`` keeps instead of training again; and, for a finished run of
    another config, the keys in which the two differ (:data:`KEEP_IGNORED` aside).
    """
    info = read_run(run_dir)
    if info.status != "ok" or info.metrics.get("status") != "done" or not (Path(run_dir) / CONFIG_FILE).is_file():
        return False, []
    ours, theirs = _leaves(config), _leaves(info.config)
    differs = sorted(k for k in set(ours) | set(theirs)
                     if k not in KEEP_IGNORED and ours.get(k, "<absent>") != theirs.get(k, "<absent>"))
    return not differs, differs


def check_run_dir(run_dir: str | Path, *, system: str | None = None, allow_unfinished: bool = False,
                  key: str = "run_dir") -> RunInfo:
    """A run directory that is to be loaded: it exists, holds ``config.yaml`` and ``checkpoints/last.pt``,
    was trained as ``system`` (if given), and finished (unless ``allow_unfinished``).

    Args:
        run_dir: the directory.
        system: the system the caller needs (``multi``, ``single``, ``joint``), or None for any.
        allow_unfinished: accept an ``unfinished`` or ``failed`` run (its last checkpoint is used).
        key: the argument that named the directory, for the messages (``runs.multi_agent``).

    Raises:
        ValueError: naming the directory, what is wrong and how to fix it.
        RunFileError: its ``config.yaml`` is damaged (not YAML, Python tags, not a run's config).
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ValueError(f"{key}: run dir {str(path)!r} does not exist; pass the folder of a finished "
                         "`phev-marl train` run.")
    info = read_run(path)
    if not info.checkpoint.is_file():
        raise ValueError(f"{key}: run dir {str(path)!r} has no checkpoint (expected {info.checkpoint}); "
                         "train it first (phev-marl train hydra.run.dir=...) or pick a finished run.")
    if not (path / CONFIG_FILE).is_file():
        raise ValueError(f"{key}: run dir {str(path)!r} has no {CONFIG_FILE}; it was not written by "
                         "`phev-marl train`.")
    cfg = load_yaml(path / CONFIG_FILE)  # RunFileError naming the file when it is damaged
    if not isinstance(cfg, dict) or not isinstance(cfg.get("agent"), dict) or not isinstance(cfg.get("vehicle"), dict):
        raise RunFileError(f"{key}: {str(path / CONFIG_FILE)!r} holds {_kind(cfg)} without the agent and vehicle "
                           "groups, not a run's config; restore it or retrain.")
    info.config = cfg
    if system is not None and info.system != system:
        raise ValueError(f"{key}: run dir {str(path)!r} was trained with agent.system={info.system}, not "
                         f"{system}; pass a run of agent.system={system} (or give this run under the key of "
                         f"its own system).")
    if info.status != "ok" and not allow_unfinished:
        raise ValueError(f"{key}: run {str(path)!r} is {info.status} ({info.reason}); finish it "
                         "(trainer.resume=true) or pass allow_unfinished=true to use its last checkpoint.")
    return info
