"""The training loop: collect, learn, evaluate, log, checkpoint, resume.

One :class:`Trainer` owns a run directory (Hydra's run dir). It collects transitions with TorchRL's
:class:`~torchrl.collectors.Collector` running the exploration policy (actor + OU noise), stores them
in a ``TensorDictReplayBuffer``, and updates actor and critic with ``DDPGLoss`` either after every
collected batch (``trainer.update_schedule=step``) or all at once when an episode ends
(``episode``, the paper's outer loop). The deterministic policy is evaluated through
``phev_marl.sim.simulate`` (the same physics) before training, every ``trainer.eval_every``
episodes and at the end.

Per finished episode, in this order: TensorBoard scalars, flush, ``metrics.json``, checkpoint. A
run killed at any point keeps everything it flushed; ``trainer.resume=true`` restarts from the last
checkpoint and tells TensorBoard to drop events logged after it (``purge_step``), so the logged
episodes continue with no gap and no duplicate.

Run directory layout::

    config.yaml              the resolved config
    .hydra/                  Hydra's config.yaml, hydra.yaml, overrides.yaml
    tb/                      TensorBoard event files
    checkpoints/last.pt      networks, targets, optimisers, OU state, RNG states, counters, history
    checkpoints/replay.pt    the replay buffer (trainer.save_replay_buffer=true)
    metrics.json             computation_time_s, convergence_episode, eval, history

Example:
    >>> from phev_marl.train.config import default_config
    >>> cfg = default_config()
    >>> cfg.trainer.episodes, cfg.trainer.max_episode_steps = 1, 50
    >>> result = Trainer(cfg, "/tmp/phev_doctest_run").train()  # doctest: +SKIP
"""

from __future__ import annotations

import io
import itertools
import json
import math
import os
import random
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from threadpoolctl import threadpool_limits

from phev_marl import cycles as _cycles
from phev_marl._io import atomic_write_bytes as _atomic_write
from phev_marl.envs.options import EnvOptions
from phev_marl.sim import simulate
from phev_marl.sim.core import Simulator
from phev_marl.sim.metrics import fuel_l_per_100km, soc_error_pct
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.baselines import Rows, baseline_rows, foreign_start_method, same_soc_gaps
from phev_marl.train.config import TrainConfig, flatten, to_container
from phev_marl.train.convergence import convergence_episode as _convergence_episode
from phev_marl.train.learners import build_learner
from phev_marl.train.logging import RunLogger, eval_figure, summary_table, validation_scalars
from phev_marl.train.policy import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointError, controller_from_learner,
                                    SUMMARY_KEYS, read_checkpoint, summary_of)
from phev_marl.train.rundir import CHECKPOINT_DIR, CONFIG_FILE, METRICS_FILE, checkpoint_path

__all__ = ["HPARAM_METRICS", "EpisodeRecord", "NonFiniteError", "TrainResult", "Trainer", "TrainerError",
           "TrainingInterrupted", "convergence_episode", "hparam_metrics", "same_soc_gaps"]

SOC_ERROR_LIMIT_PCT = 5.0
"""The charge-sustaining threshold of the paper (and of most test regulations), %."""
REPLAY_NAME = "replay.pt"
SELECTION_RULE = (
    "the kept policy is the best-validated one: validated before training and every trainer.eval_every "
    "episodes on trainer.validation_cycles x trainer.validation_socs (the training distribution, never "
    "the test cycles trainer.eval_cycles), each policy at its best target of trainer.validation_ref_shifts "
    "(kept with it); charge-sustaining in every case (SoC error <= "
    "trainer.selection_soc_error_pct) beats not; then the lower mean SoC-corrected fuel; else the smaller worst "
    "SoC error (trainer.selection_key)"
)
CONVERGENCE_CRITERION = (
    "first episode e such that the moving average (window trainer.convergence_window, ending at each "
    "episode) of the total episode reward stays, from e to the last episode, within "
    "trainer.convergence_band * |final moving average| of the final moving average; null if it stayed "
    "there for fewer than window episodes (not converged); phev_marl.train.convergence"
)


class TrainerError(ValueError):
    """The run cannot start (e.g. ``trainer.resume=true`` without a checkpoint); names what to fix."""


class NonFiniteError(RuntimeError):
    """A loss, an action or a network parameter became NaN or infinite; the run stops there and the
    last checkpoint (written before it) stays as it was."""


class TrainingInterrupted(Exception):
    """SIGINT (Ctrl-C) or SIGTERM stopped training; a checkpoint and ``metrics.json`` (``status:
    interrupted``) were written. ``exit_code`` is 128 + the signal number (130, 143)."""

    def __init__(self, signum: int, run_dir: Path, episode: int) -> None:
        self.signum, self.run_dir, self.episode = signum, run_dir, episode
        self.exit_code = 128 + int(signum)
        name = signal.Signals(signum).name
        super().__init__(f"{name} after episode {episode}: checkpoint and metrics.json (status: interrupted) written "
                         f"in {run_dir}; continue with the same command plus trainer.resume=true "
                         f"hydra.run.dir={run_dir}")


RESUME_FREE_KEYS: tuple[str, ...] = (
    "trainer.episodes", "trainer.resume", "trainer.progress", "trainer.num_threads", "trainer.checkpoint_every",
    "trainer.compare_baselines", "trainer.save_replay_buffer", "run_name",
)
"""Config keys a resumed run may change (``logger.*`` too); every other key must equal the run's, so
that the continued run is the one that was started."""


@dataclass
class EpisodeRecord:
    """What one training episode produced (one row of ``metrics.json`` ``history``)."""

    episode: int
    frames: int
    steps: int
    reward: dict[str, float]
    reward_total: float
    fuel_l_per_100km: float
    fuel_corrected_l_per_100km: float
    soc_end: float
    soc_error_pct: float
    loss_actor: float | None
    loss_critic: float | None
    updates: int
    ou_eps: float
    frames_per_s: float
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class TrainResult:
    """The outcome of :meth:`Trainer.train`."""

    run_dir: Path
    episodes: int
    frames: int
    computation_time_s: float
    convergence_episode: int | None
    eval: dict[str, dict[str, float]]
    eval_start: dict[str, dict[str, float]]
    eval_last: dict[str, dict[str, float]] = field(default_factory=dict)
    best_episode: int | None = None
    history: list[EpisodeRecord] = field(default_factory=list)
    system: str = "multi"
    eval_initial_soc: float = EnvOptions().initial_soc
    vehicle_name: str = "immd_phev"
    gap_to_dp_same_soc_pct: dict[str, float] = field(default_factory=dict)

    def table(self) -> str:
        """The learned system's evaluation, before and after training."""
        label = {"multi": "multi-agent", "single": "single-agent", "joint": "joint"}.get(self.system, self.system)
        rows = {f"{label} (start)": self.eval_start}
        if self.eval_last and self.eval_last is not self.eval:
            rows[f"{label} (last)"] = self.eval_last
        rows[label] = self.eval
        return (f"Trained {self.episodes} episodes ({self.frames} frames) in {self.computation_time_s:.0f} s; "
                f"convergence episode: {self.convergence_episode}; kept the policy of episode {self.best_episode} "
                f"(best on the validation cases, not on these test cycles)\n" + summary_table(rows))

    def baseline_table(self, precomputed: tuple[Rows, dict[str, float]] | None = None) -> str:
        """The learned system beside the rule-based and DP baselines (``phev_marl.control``); their rows are
        computed here unless ``precomputed`` (:func:`~phev_marl.train.baselines.baseline_rows`) gives them."""
        label = {"multi": "multi-agent", "single": "single-agent", "joint": "joint"}.get(self.system, self.system)
        rows: dict[str, dict[str, dict[str, float]]] = {}
        baselines, gaps = _baselines(list(self.eval), self.eval_initial_soc, self.vehicle_name, self.eval, label,
                                      self.gap_to_dp_same_soc_pct, precomputed)
        rows.update(baselines)
        rows[label] = self.eval
        text = ("Same-SoC gap to DP (raw fuel with starts against the DP optimum from the same initial SoC to the "
                "same end SoC; no price for SoC, docs/metrics.md):\n"
                + "\n".join(f"  {m:<20} " + "  ".join(f"{c} {g:+.1f} %" for c, g in per.items()) for m, per in gaps.items())
                + "\nComparison (fuel with engine starts, and SoC-corrected; docs/metrics.md):\n" + summary_table(rows))
        over = [c for c, m in self.eval.items() if m["soc_error_pct"] > SOC_ERROR_LIMIT_PCT]
        if over:
            text += (f"\nnote: the {label} SoC error exceeds {SOC_ERROR_LIMIT_PCT:g} % on {', '.join(over)}: it is not "
                     "charge-sustaining there, and the corrected fuel prices its SoC change at the best "
                     "fuel-to-battery efficiency.")
        return text


def _baselines(cycles: list[str], soc0: float, vehicle_name: str, learned: dict[str, dict[str, float]],
               label: str, learned_gaps: dict[str, float] | None = None,
               precomputed: tuple[Rows, dict[str, float]] | None = None) -> tuple[Rows, dict[str, dict[str, float]]]:
    """Rule-based and DP on the test cycles, and the same-SoC gap to DP of rule-based and the learned
    policy (per cycle, %; ``learned_gaps``: the learned policy's, if the trainer already has them;
    ``precomputed``: :func:`~phev_marl.train.baselines.baseline_rows`'s result, e.g. from a
    :class:`~phev_marl.train.baselines.BaselineWorker`)."""
    out, rule_gaps = precomputed or baseline_rows(cycles, soc0, vehicle_name, SUMMARY_KEYS)
    gaps = {"rule-based": rule_gaps}
    gaps[label] = dict(learned_gaps) if learned_gaps else same_soc_gaps(
        learned, soc0, Simulator(load_vehicle(vehicle_name)))
    return out, gaps


HPARAM_METRICS: tuple[str, ...] = ("gap_to_dp_same_soc_pct", "fuel_total_corrected_l_per_100km", "soc_error_pct")
"""The final evaluation metrics per test cycle that TensorBoard's HParams dashboard shows (tags
``final/<cycle>/<metric>``; the gap only with ``trainer.compare_baselines=true``, it needs a DP solve),
beside ``final/convergence_episode``."""


def hparam_metrics(cfg: DictConfig) -> list[str]:
    """The HParams metric tags of a run: :data:`HPARAM_METRICS` per test cycle and the convergence episode."""
    names = [m for m in HPARAM_METRICS if m != "gap_to_dp_same_soc_pct" or cfg.trainer.compare_baselines]
    return [f"final/{c}/{m}" for c in cfg.trainer.eval_cycles for m in names] + ["final/convergence_episode"]


def convergence_episode(rewards: list[float], window: int, band: float) -> int | None:
    """The convergence episode of a learning curve, or None (one definition for the project:
    :func:`phev_marl.train.convergence.convergence_episode`, see :data:`CONVERGENCE_CRITERION`).

    Example:
        >>> convergence_episode([-10, -8, -5, -4, -4, -4, -4], window=2, band=0.05)
        5
    """
    return _convergence_episode(rewards, window=window, band=band).episode


def selection_key(cases: dict[str, dict[str, float]], limit_pct: float = SOC_ERROR_LIMIT_PCT) -> tuple[int, float, float]:
    """How the trainer ranks policies on the validation cases (smaller is better).

    A policy that is charge-sustaining in every case (SoC error of eq. 28 at most ``limit_pct``,
    ``trainer.selection_soc_error_pct``; :data:`SOC_ERROR_LIMIT_PCT` by default) beats one that is
    not; among charge-sustaining policies the lower mean SoC-corrected fuel wins; among the others the smaller worst SoC error. Returns ``(0,
    worst SoC error or 0, mean corrected fuel)`` for a sustaining policy, ``(1, worst SoC error,
    mean corrected fuel)`` otherwise (the last entry is logged either way). The fuel includes the
    engine starts' fuel (``fuel_total_corrected_l_per_100km``) where the summary has it.

    Example:
        >>> selection_key({"a": {"soc_error_pct": 1.0, "fuel_corrected_l_per_100km": 5.0}})
        (0, 0.0, 5.0)
    """
    worst = max(m["soc_error_pct"] for m in cases.values())
    key = "fuel_total_corrected_l_per_100km"  # with the engine starts' fuel, when the summary has it
    fuel = float(np.mean([m.get(key, m["fuel_corrected_l_per_100km"]) for m in cases.values()]))
    if worst <= limit_pct:
        return (0, 0.0, fuel)
    return (1, float(worst), fuel)


AUTO_THREADS = 2
"""Threads ``trainer.num_threads=auto`` uses where it may: two. One update of the default run (batch
1024, 3 x 64 networks) took 9.1 ms on two threads against 13.4 ms on one on the 2-core development
machine (``benchmarks/bench_update.py --batches 1024 --threads 1,2``) (the whole default run: 115 s against 168 s wall, the same run to the last bit there;
docs/training.md, Performance); more threads gain little on these small matrices."""


def resolve_threads(value: Any) -> int:
    """The thread count ``trainer.num_threads`` asks for: an integer as given, or for ``"auto"``
    :data:`AUTO_THREADS`, but 1 where the process may use fewer than two cores
    (``os.sched_getaffinity``; a Slurm job's allocation) or is a job of a launcher that runs its jobs
    side by side on this machine: Hydra's joblib launcher (a loky worker) or ``submitit_local``
    (``SUBMITIT_LOCAL_JOB_ID`` set).

    Two processes with two spinning OpenMP threads each on two cores run 5x slower than with one
    thread each (measured: 160 s of updates against 24 s for the same 128 episodes), so jobs that share
    the cores want one thread each.

    Example:
        >>> resolve_threads(3), resolve_threads("auto") in (1, 2)
        (3, True)
    """
    if str(value) != "auto":
        return int(value)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    side_by_side = foreign_start_method() is not None or "SUBMITIT_LOCAL_JOB_ID" in os.environ
    return 1 if cores < AUTO_THREADS or side_by_side else AUTO_THREADS


def set_threads(n: int) -> None:
    """Use ``n`` CPU threads for torch, the simulator's numba kernel and numpy's BLAS, and flush denormals.

    numba first: launching its OpenMP threading layer resets the OpenMP thread count that torch
    shares (measured: torch went from 1 to 2 threads, and a 2-thread update on a loaded 2-core machine
    ran 10-20 times slower than on one thread). numpy's BLAS (the validation's ``NumpyActor``) is
    limited through threadpoolctl: with its default two OpenBLAS threads the updates of a 192-episode
    run took 30.2-30.7 s, with one 26.8-29.0 s (docs/training.md, Performance).
    """
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    torch.set_num_threads(n)
    threadpool_limits(limits=n, user_api="blas")  # applies now and stays (no context manager)
    # Denormal floats appear in the trained networks (Adam's moments, small weights) and slow every
    # CPU matmul down: one update of a trained two-agent DDPG at batch 1024 took 157-196 ms, 14-17 ms
    # with denormals flushed to zero (measured on a checkpoint of the default run).
    torch.set_flush_denormal(True)


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether the episode count passed a multiple of ``every`` going from ``before`` to ``after``."""
    return every > 0 and after // every > before // every


def _mean_record(records: list[EpisodeRecord]) -> EpisodeRecord:
    """One record for a group of episodes that ended together: the mean of each number, the last
    episode's index, frame count and wall time."""
    last = records[-1]
    mean = lambda xs: float(np.mean(xs))  # noqa: E731
    losses_a = [r.loss_actor for r in records if r.loss_actor is not None]
    losses_c = [r.loss_critic for r in records if r.loss_critic is not None]
    return EpisodeRecord(
        episode=last.episode, frames=last.frames, steps=int(round(mean([r.steps for r in records]))),
        reward={a: mean([r.reward[a] for r in records]) for a in last.reward},
        reward_total=mean([r.reward_total for r in records]),
        fuel_l_per_100km=mean([r.fuel_l_per_100km for r in records]),
        fuel_corrected_l_per_100km=mean([r.fuel_corrected_l_per_100km for r in records]),
        soc_end=mean([r.soc_end for r in records]), soc_error_pct=mean([r.soc_error_pct for r in records]),
        loss_actor=mean(losses_a) if losses_a else None, loss_critic=mean(losses_c) if losses_c else None,
        updates=last.updates, ou_eps=last.ou_eps, frames_per_s=sum(r.frames_per_s for r in records),
        wall_time_s=last.wall_time_s)


def _atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` through the one atomic writer (phev_marl._io): a kill leaves the old or the new file."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    _atomic_write(path, buf.getvalue())


def _as_tuple(x: Any) -> Any:
    """``random.getstate()`` after a round trip through a checkpoint (nested lists back to tuples)."""
    return tuple(_as_tuple(v) for v in x) if isinstance(x, (list, tuple)) else x


def _env_rngs(learner: Any) -> list[np.random.Generator]:
    """The generators that draw the episodes (cycle order, initial SoC): one per vehicle of the batched
    env, or the one of the Python env under TorchRL's wrappers."""
    base = learner.env.base_env
    if hasattr(base, "vehicle_rngs"):
        return base.vehicle_rngs
    env = base._env
    return [getattr(env, "unwrapped", env).np_random]


class Trainer:
    """Train one DDPG system into a run directory.

    Args:
        cfg: the composed, validated config (``DictConfig`` of :class:`TrainConfig`).
        run_dir: the run directory (created).
        hydra_cfg: Hydra's config of this job, to write ``.hydra/`` (None outside Hydra).

    Raises:
        TrainerError: ``trainer.resume=true`` without ``checkpoints/last.pt`` in ``run_dir``, or a
            run directory that already holds a run and ``trainer.resume=false``.
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path, hydra_cfg: Any = None) -> None:
        if not isinstance(cfg, DictConfig):
            cfg = OmegaConf.structured(cfg)
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        t = cfg.trainer
        ckpt = checkpoint_path(self.run_dir)
        if t.resume and not ckpt.is_file():
            raise TrainerError(f"trainer.resume=true but {ckpt} does not exist; point hydra.run.dir at the run "
                               "to continue, or drop trainer.resume.")
        if not t.resume and ckpt.is_file():
            raise TrainerError(f"{self.run_dir} already holds a run ({ckpt}); continue it with trainer.resume=true "
                               "or pick a new hydra.run.dir.")
        # Everything is checked before anything is written: a rejected resume leaves the run untouched.
        saved = self._check_resume(ckpt) if t.resume else None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / CHECKPOINT_DIR).mkdir(exist_ok=True)
        self._write_config(hydra_cfg)

        self.num_threads = resolve_threads(t.num_threads)
        set_threads(self.num_threads)
        seed = int(cfg.seed)
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

        self.vehicle = load_vehicle(str(cfg.vehicle.name))
        self.simulator = Simulator(self.vehicle)
        self.learner = build_learner(cfg, seed=seed, vehicle=self.vehicle)
        a = cfg.agent
        self.buffer = self.learner.make_replay_buffer(int(a.buffer_size))
        self.eval_soc = float(t.eval_initial_soc if t.eval_initial_soc is not None else cfg.env.initial_soc)
        self._ref_shifts = np.array([float(x) for x in t.validation_ref_shifts])  # the targets validation tries
        # The validation cycles in batches of equal time axes: one simulate call drives a batch's cycles x
        # SoCs x shifts (12 phase orders x 3 x 4 = 144 vehicles in 0.3-0.5 s, instead of 12 calls of 12).
        groups: dict[bytes, list[Any]] = {}
        for name in t.validation_cycles:
            cyc = _cycles.load(str(name))
            groups.setdefault(cyc.time_s.tobytes(), []).append((str(name), cyc))
        self._validation_batches = list(groups.values())

        self.episode = 0
        self.frames = 0
        self.updates = 0
        self.computation_time_s = 0.0
        self.time_update_s = 0.0   # gradient updates (replay sampling included)
        self.time_eval_s = 0.0     # deterministic evaluations
        self.status: str = "running"
        self.error: str | None = None
        self.history: list[EpisodeRecord] = []
        self.eval_history: list[dict[str, Any]] = []
        self.eval_start: dict[str, dict[str, float]] = {}
        self.eval_last: dict[str, dict[str, float]] = {}
        self.eval_best: dict[str, dict[str, float]] = {}
        self.best: dict[str, Any] | None = None  # the best-validated policy: episode, score, actor weights
        self.eval_gaps: dict[str, float] = {}  # the kept policy's same-SoC gap to DP per test cycle, %
        self._update_credit = 0.0
        self._resumed = False
        self._saved_rng: dict[str, Any] | None = None
        self._stop_signal: int | None = None
        if saved is not None:
            self._load_checkpoint(saved)
            self._resumed = True
        enabled = cfg.logger.backend == "tensorboard"
        self.log = RunLogger(self.run_dir, str(cfg.logger.log_dir), purge_step=self.episode + 1 if self._resumed else None,
                             enabled=enabled)
        if enabled and cfg.logger.hparams:
            self.log.hparams(flatten(to_container(cfg)), hparam_metrics(cfg), resumed=self._resumed)

    # -- files -------------------------------------------------------------------------------------

    def _write_config(self, hydra_cfg: Any) -> None:
        def write(path: Path, node: Any) -> None:  # through the one atomic writer: a kill leaves a whole file
            _atomic_write(path, OmegaConf.to_yaml(OmegaConf.create(node)).encode())

        resolved = to_container(self.cfg)
        write(self.run_dir / CONFIG_FILE, resolved)
        if hydra_cfg is not None:
            hdir = self.run_dir / ".hydra"
            hdir.mkdir(exist_ok=True)
            write(hdir / "config.yaml", resolved)
            write(hdir / "hydra.yaml", {"hydra": OmegaConf.to_container(hydra_cfg, resolve=False)})
            write(hdir / "overrides.yaml", list(hydra_cfg.overrides.task))

    def _metrics(self) -> dict[str, Any]:
        rewards = [h.reward_total for h in self.history]
        conv = convergence_episode(rewards, int(self.cfg.trainer.convergence_window),
                                   float(self.cfg.trainer.convergence_band))
        return {
            "system": str(self.cfg.agent.system),
            "critic": str(self.cfg.agent.critic),
            "episodes": self.episode,
            "frames": self.frames,
            "updates": self.updates,
            "computation_time_s": self.computation_time_s,
            "frames_per_s": self.frames / self.computation_time_s if self.computation_time_s > 0 else None,
            "status": self.status,
            "error": self.error,
            # Environment stepping, exploration and bookkeeping: the rest of the training wall time.
            "time_collect_s": max(0.0, self.computation_time_s - self.time_update_s - self.time_eval_s),
            "time_update_s": self.time_update_s,
            "time_eval_s": self.time_eval_s,
            "num_threads": self.num_threads,  # trainer.num_threads as resolved (auto: 1 or 2)
            "convergence_episode": conv,
            "convergence_criterion": CONVERGENCE_CRITERION,
            "eval_initial_soc": self.eval_soc,
            # The test cycles (never used to select): the kept (best-validated) policy, the last one
            # and the untrained one. "eval" is the kept policy's.
            "eval": self.eval_best or self.eval_last,
            "eval_last": self.eval_last,
            "eval_start": self.eval_start,
            "gap_to_dp_same_soc_pct": self.eval_gaps or None,  # the kept policy's, at the end (compare_baselines)
            "best_episode": None if self.best is None else self.best["episode"],
            "best_validation": None if self.best is None else self.best["cases"],
            "best_ref_shift": None if self.best is None else float(self.best.get("ref_shift", 0.0)),
            "selection_rule": SELECTION_RULE,
            "validation_history": self.eval_history,
            "history": [h.to_dict() for h in self.history],
        }

    def _write_metrics(self) -> None:
        _atomic_write(self.run_dir / METRICS_FILE, json.dumps(self._metrics(), indent=1).encode())

    def _check_resume(self, ckpt: Path) -> dict[str, Any]:
        """Read the checkpoint and check it against this config (before anything is written).

        Raises:
            TrainerError: naming the file: unreadable, foreign or another version, another system, a
                config that differs in a key other than :data:`RESUME_FREE_KEYS` / ``logger.*``, or
                fewer ``trainer.episodes`` than already trained.
        """
        try:
            state = read_checkpoint(ckpt, system=str(self.cfg.agent.system))
        except CheckpointError as exc:
            raise TrainerError(f"cannot resume: {exc}") from None
        old = flatten(state.get("config") or {})
        new = flatten(to_container(self.cfg))
        free = lambda k: k in RESUME_FREE_KEYS or k.startswith("logger.")  # noqa: E731
        diff = sorted(k for k in set(old) | set(new) if not free(k) and old.get(k, "<absent>") != new.get(k, "<absent>"))
        if diff:
            shown = ", ".join(f"{k}: run {old.get(k, '<absent>')!r} vs now {new.get(k, '<absent>')!r}" for k in diff[:6])
            raise TrainerError(f"cannot resume {ckpt}: the config differs from the run's in {len(diff)} key(s) ({shown}"
                               f"{', ...' if len(diff) > 6 else ''}); resume with the run's own config (its "
                               "config.yaml) or start a new run dir. Nothing was written.")
        done = int(state["episode"])
        if int(self.cfg.trainer.episodes) < done:
            raise TrainerError(f"cannot resume {ckpt}: the run already trained {done} episodes, more than "
                               f"trainer.episodes={int(self.cfg.trainer.episodes)}; set trainer.episodes >= {done}. "
                               "Nothing was written.")
        return state

    def _env_core(self) -> Any:
        """The env core of the learner's env (the batched TorchRL env's, or the wrapped Python env's)."""
        base = self.learner.env.base_env
        if hasattr(base, "core"):
            return base.core
        env = base._env  # TorchRL's PettingZooWrapper / GymWrapper hold the Python env here
        return getattr(env, "unwrapped", env).core

    def _save_checkpoint(self) -> None:
        core = self._env_core()
        np_state = np.random.get_state()
        state = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "system": str(self.cfg.agent.system),
            "config": to_container(self.cfg),
            "learner": self.learner.state_dict(),
            "episode": self.episode,
            "frames": self.frames,
            "updates": self.updates,
            "update_credit": self._update_credit,
            "computation_time_s": self.computation_time_s,
            "time_update_s": self.time_update_s,
            "time_eval_s": self.time_eval_s,
            "history": [h.to_dict() for h in self.history],
            "eval_history": self.eval_history,
            "eval_start": self.eval_start,
            "eval_last": self.eval_last,
            "eval_best": self.eval_best,
            "best": self.best,
            # Every vehicle sits at the start of an episode: a resume replays that reset and continues
            # bit for bit (with the replay buffer saved). Otherwise the running episodes restart.
            "exact_resume": bool(np.all(core.k == 0)) and bool(self.cfg.trainer.save_replay_buffer),
            "rng": {"torch": torch.get_rng_state(),
                    "numpy": {"kind": np_state[0], "keys": torch.from_numpy(np_state[1].astype(np.int64)),
                              "pos": int(np_state[2]), "has_gauss": int(np_state[3]),
                              "cached_gaussian": float(np_state[4])},
                    "python": random.getstate(),
                    "env": [g.bit_generator.state for g in _env_rngs(self.learner)],
                    "env_at_reset": list(core.rng_state_at_reset)},
        }
        if self.cfg.trainer.save_replay_buffer:  # the buffer first: a checkpoint never points past its buffer
            _atomic_torch_save(self.buffer.state_dict(), self.run_dir / CHECKPOINT_DIR / REPLAY_NAME)
        _atomic_torch_save(state, checkpoint_path(self.run_dir))

    def _load_checkpoint(self, state: dict[str, Any]) -> None:
        """Counters, networks, history and the replay buffer from a checked checkpoint. The random
        states are restored later (:meth:`_restore_rng`), once everything that draws has been built."""
        self.learner.load_state_dict(state["learner"])
        self.episode = int(state["episode"])
        self.frames = int(state["frames"])
        self.updates = int(state["updates"])
        self._update_credit = float(state.get("update_credit", 0.0))
        self.computation_time_s = float(state["computation_time_s"])
        self.time_update_s = float(state.get("time_update_s", 0.0))
        self.time_eval_s = float(state.get("time_eval_s", 0.0))
        self.history = [EpisodeRecord(**h) for h in state["history"]]
        self.eval_history = list(state["eval_history"])
        self.eval_start = dict(state["eval_start"])
        self.eval_last = dict(state["eval_last"])
        self.eval_best = dict(state.get("eval_best") or {})
        self.best = state.get("best")
        self._saved_rng = state["rng"]
        replay = self.run_dir / CHECKPOINT_DIR / REPLAY_NAME
        exact = bool(state.get("exact_resume", False))
        if self.cfg.trainer.save_replay_buffer and replay.is_file():
            try:
                self.buffer.load_state_dict(torch.load(replay, map_location="cpu", weights_only=True))
            except Exception as exc:  # noqa: BLE001 - any failure to read it is a damaged file
                raise TrainerError(f"cannot resume: the replay buffer {replay} is unreadable ({type(exc).__name__}: "
                                   f"{str(exc).splitlines()[0] if str(exc) else ''}); delete it to resume with an "
                                   "empty buffer, or restore it.") from None
        else:
            exact = False
        if not exact:
            warnings.warn(f"resuming {self.run_dir} from episode {self.episode}: the checkpoint was taken in the middle "
                          "of episodes or without the replay buffer (trainer.save_replay_buffer=false), so the run "
                          "continues from its networks but not bit for bit as an uninterrupted run would.",
                          stacklevel=2)

    def _restore_rng(self, collector: Any) -> None:
        """Restore the random states of a resumed run after the collector was built (building it resets
        the env and runs the policy), then replay the env's last reset so every vehicle starts the
        episode the uninterrupted run would have driven."""
        rng = self._saved_rng
        if rng is None:
            return
        torch.set_rng_state(rng["torch"])
        n = rng["numpy"]
        np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                             n["cached_gaussian"]))
        random.setstate(_as_tuple(rng["python"]))
        gens = _env_rngs(self.learner)
        at_reset = rng.get("env_at_reset") or []
        for g, st, st0 in zip(gens, rng["env"], at_reset + [None] * (len(gens) - len(at_reset))):
            g.bit_generator.state = st0 if st0 is not None else st
        collector.reset()
        self._saved_rng = None

    # -- evaluation ---------------------------------------------------------------------------------

    def _controller(self, actor_state: dict[str, torch.Tensor] | None = None,
                    soc_ref_shift: float | np.ndarray = 0.0) -> Any:
        return controller_from_learner(self.learner, actor_state=actor_state, soc_ref_shift=soc_ref_shift)

    def evaluate(self, step: int, actor_state: dict[str, torch.Tensor] | None = None,
                 tag: str = "eval", soc_ref_shift: float = 0.0) -> dict[str, dict[str, float]]:
        """Drive every test cycle (``trainer.eval_cycles``) with the deterministic policy (the current
        actor, or ``actor_state``, tracking ``soc_ref_shift`` off the initial SoC); log the metrics and
        figures under ``tag``. Never used to select."""
        t0 = time.perf_counter()
        ctrl = self._controller(actor_state, soc_ref_shift)
        results: dict[str, dict[str, float]] = {}
        scalars: dict[str, float] = {}
        figures = self.log.enabled and bool(self.cfg.logger.figures)
        for name in self.cfg.trainer.eval_cycles:
            res = simulate(ctrl, str(name), self.eval_soc, simulator=self.simulator,
                           record="all" if figures else "summary")
            m = summary_of(res.summary)
            results[str(name)] = m
            for k, v in m.items():
                scalars[f"{tag}/{name}/{k}"] = v
            if figures:
                self.log.figure(f"{tag}/{name}/soc_and_engine", eval_figure(
                    res.trace, self.vehicle, f"{name}, episode {step}: corrected fuel "
                    f"{m['fuel_corrected_l_per_100km']:.3f} L/100km, end SoC {m['soc_end']:.3f}"), step)
        self.log.scalars(scalars, step)
        self.time_eval_s += time.perf_counter() - t0
        return results

    def validate(self, step: int) -> dict[str, dict[str, float]]:
        """Score the current deterministic policy (the averaged actor with ``agent.policy_ema_tau > 0``)
        on the validation cases (the training distribution:
        ``trainer.validation_cycles`` x ``trainer.validation_socs``) and keep it if it beats the best
        so far (:func:`selection_key`).

        Each policy is driven with each target of ``trainer.validation_ref_shifts`` (a shift off the
        initial SoC) and scored with the best of them (the first listed of equal keys): the kept policy
        keeps its shift (``best["ref_shift"]``), which ``evaluate``, ``load_controller`` and the exports
        apply. One ``simulate`` call drives all cycles of a length at once: the vehicles are the
        cycles x the SoCs x the shifts (each drives as it would alone)."""
        t0 = time.perf_counter()
        policy = self.learner.policy_state()  # the averaged actor (agent.policy_ema_tau > 0), else None: the online one
        shifts = self._ref_shifts
        socs = np.array([float(x) for x in self.cfg.trainer.validation_socs])
        per_case = socs.size * shifts.size  # vehicle i of a cycle: SoC i // n_shifts, shift i % n_shifts
        soc0 = np.repeat(socs, shifts.size)
        per_shift: list[dict[str, dict[str, float]]] = [{} for _ in shifts]
        results: dict[str, list[dict[str, Any]]] = {}
        for batch in self._validation_batches:
            ctrl = self._controller(policy, np.tile(shifts, socs.size * len(batch)))
            res = simulate(ctrl, [cyc for _, cyc in batch for _ in range(per_case)], np.tile(soc0, len(batch)),
                           simulator=self.simulator, record="summary")
            for b, (name, _) in enumerate(batch):
                results[name] = res.summary[b * per_case:(b + 1) * per_case]
        for name in self.cfg.trainer.validation_cycles:  # in the configured order
            for i, summ in enumerate(results[str(name)]):
                per_shift[i % shifts.size][f"{name}@{soc0[i]:g}"] = summary_of(summ)
        limit = float(self.cfg.trainer.selection_soc_error_pct)
        keys = [selection_key(c, limit) for c in per_shift]
        j = min(range(shifts.size), key=keys.__getitem__)
        cases, key, ref_shift = per_shift[j], keys[j], float(shifts[j])
        scalars = validation_scalars(cases, bool(self.cfg.logger.per_case_scalars))
        scalars["val/fuel_corrected_l_per_100km"] = key[2]
        scalars["val/soc_error_max_pct"] = max(m["soc_error_pct"] for m in cases.values())
        if shifts.size > 1:
            scalars["val/ref_shift"] = ref_shift
        self.log.scalars(scalars, step)
        self.eval_history.append({"episode": step, "frames": self.frames, "score": list(key), "ref_shift": ref_shift,
                                  **cases})
        if self.best is None or key < tuple(self.best["score"]):
            actor = policy if policy is not None else {
                k: v.detach().clone() for k, v in self.learner.actor_net.state_dict().items()}
            self.best = {"episode": step, "score": list(key), "actor": actor, "cases": cases, "ref_shift": ref_shift}
        self.time_eval_s += time.perf_counter() - t0
        return cases

    # -- training -----------------------------------------------------------------------------------

    def _episode_record(self, nxt: Any, frames_in_episode: int, losses: list[tuple[float, float]],
                        n_updates: int, wall_s: float, frames_total: int) -> EpisodeRecord:
        keys = self.learner.keys
        er = nxt.get(keys.episode_reward).reshape(-1).tolist()  # one value per agent
        reward = {agent: float(er[i]) for i, agent in enumerate(self.learner.agents)}

        def info(name: str) -> float:
            return float(nxt.get(keys.info(name)).reshape(-1)[0])

        steps = frames_in_episode
        distance = info("distance_km")  # driven this episode (its own cycle of a mix, truncated or not)
        soc_end = info("soc")
        soc0 = info("soc_initial")
        return EpisodeRecord(
            episode=self.episode,
            frames=frames_total,
            steps=steps,
            reward=reward,
            reward_total=float(sum(reward.values())),
            fuel_l_per_100km=fuel_l_per_100km(info("fuel_g"), distance, self.vehicle),
            fuel_corrected_l_per_100km=fuel_l_per_100km(info("fuel_corrected_g"), distance, self.vehicle),
            soc_end=soc_end,
            soc_error_pct=soc_error_pct(soc0, soc_end),
            loss_actor=float(np.mean([x[0] for x in losses])) if losses else None,
            loss_critic=float(np.mean([x[1] for x in losses])) if losses else None,
            updates=n_updates,
            ou_eps=self.learner.eps,
            frames_per_s=frames_in_episode / wall_s if wall_s > 0 else float("nan"),
            wall_time_s=self.computation_time_s,
        )

    def _log_episode(self, rec: EpisodeRecord) -> None:
        s: dict[str, float] = {f"train/reward/{agent}": r for agent, r in rec.reward.items()}
        s["train/reward/total"] = rec.reward_total
        s["train/fuel_l_per_100km"] = rec.fuel_l_per_100km
        s["train/fuel_corrected_l_per_100km"] = rec.fuel_corrected_l_per_100km
        s["train/soc_end"] = rec.soc_end
        s["train/soc_error_pct"] = rec.soc_error_pct
        if rec.loss_actor is not None:
            s["train/loss_actor"] = rec.loss_actor
            s["train/loss_critic"] = rec.loss_critic  # type: ignore[assignment]
        s["train/ou_eps"] = rec.ou_eps
        s["train/frames_per_s"] = rec.frames_per_s
        s["train/wall_time_s"] = rec.wall_time_s
        s["train/updates"] = float(self.updates)
        self.log.scalars(s, rec.episode)

    def _do_updates(self, n: int, losses: list[tuple[float, float]]) -> int:
        t = self.cfg.trainer
        if n <= 0 or self.frames < int(t.learning_starts) or len(self.buffer) < int(self.cfg.agent.batch_size):
            return 0
        t0 = time.perf_counter()
        # One draw for the round's n minibatches (uniform with replacement, as n draws; 0.1-0.4 ms an
        # update less, benchmarks/bench_update.py).
        b = int(self.cfg.agent.batch_size)
        big = self.buffer.sample(n * b)
        for i in range(n):
            losses.append(self.learner.update(big[i * b:(i + 1) * b]))
        self.time_update_s += time.perf_counter() - t0
        self.updates += n
        return n

    def train(self) -> TrainResult:
        """Run (or continue) training to ``trainer.episodes`` episodes; returns the result.

        Every artefact is on disk as soon as its episode ends (see the module docstring).
        ``metrics.json`` says ``status``: ``running`` while it trains, ``done`` at the end, ``failed``
        (with ``error``) if it raised; a killed run stays ``running``.
        """
        self.status, self.error = "running", None
        handlers = self._install_signal_handlers()
        try:
            return self._train()
        except TrainingInterrupted:
            raise
        except KeyboardInterrupt:  # a second signal: stop at once; the files on disk are whole
            self.status, self.error = "interrupted", "stopped at once by a second signal (no new checkpoint)"
            try:
                self._write_metrics()
            finally:
                raise
        except BaseException as exc:
            self.status, self.error = "failed", f"{type(exc).__name__}: {exc}"
            try:
                self._write_metrics()
            finally:
                raise
        finally:
            for signum, handler in handlers.items():
                signal.signal(signum, handler)

    def _install_signal_handlers(self) -> dict[int, Any]:
        """SIGINT and SIGTERM only set a flag; the loop stops at the end of the current round of
        updates, writes a checkpoint and ``metrics.json`` and raises :class:`TrainingInterrupted`. A
        second signal stops at once (the files on disk are written atomically, so they stay whole)."""
        def handler(signum: int, frame: Any) -> None:  # noqa: ARG001
            if self._stop_signal is not None:
                raise KeyboardInterrupt
            self._stop_signal = signum
            print(f"\nphev-marl train: {signal.Signals(signum).name} received; stopping after this round of updates "
                  "(again to stop at once)", file=sys.stderr, flush=True)

        old: dict[int, Any] = {}
        for signum in (signal.SIGINT, signal.SIGTERM):
            try:
                old[signum] = signal.signal(signum, handler)
            except ValueError:  # not the main thread: signals stay with the caller
                pass
        return old

    def _interrupt(self) -> None:
        """Write the checkpoint and metrics of an interrupted run, then raise TrainingInterrupted."""
        signum = int(self._stop_signal)  # type: ignore[arg-type]
        self.status, self.error = "interrupted", f"{signal.Signals(signum).name} after episode {self.episode}"
        self._save_checkpoint()
        self._write_metrics()
        self.log.flush()
        raise TrainingInterrupted(signum, self.run_dir, self.episode)

    def _check_finite(self, batch: Any, losses: list[tuple[float, float]], n_new: int) -> None:
        """Stop with :class:`NonFiniteError` if this round's losses, the collected actions or any network
        parameter is NaN or infinite (before any checkpoint of this round is written)."""
        where = f"episode {self.episode + 1}, frame {self.frames}, update {self.updates}"
        for actor_loss, critic_loss in losses[len(losses) - n_new:]:
            if not (math.isfinite(actor_loss) and math.isfinite(critic_loss)):
                raise NonFiniteError(f"non-finite loss at {where}: actor {actor_loss}, critic {critic_loss}; the "
                                     "learning rates may be too large. The last checkpoint is kept as it was.")
        action = batch.get(self.learner.keys.action)
        if not bool(torch.isfinite(action).all()):
            raise NonFiniteError(f"non-finite action at {where}: the actor's output is NaN or infinite. The last "
                                 "checkpoint is kept as it was.")
        if n_new:
            for name, p in self.learner.loss.named_parameters():
                if not bool(torch.isfinite(p).all()):
                    raise NonFiniteError(f"non-finite parameter {name} at {where} (a NaN or infinite gradient "
                                         "reached it). The last checkpoint is kept as it was.")

    def _train(self) -> TrainResult:
        from torchrl.collectors import Collector
        from tqdm import tqdm

        cfg, t = self.cfg, self.cfg.trainer
        learner = self.learner
        keys = learner.keys
        target = int(t.episodes)
        t_start = time.perf_counter()
        base_time = self.computation_time_s
        if not self._resumed:
            self.eval_start = self.evaluate(0)
            self.eval_last = self.eval_start
            self.validate(0)
            self.computation_time_s = base_time + time.perf_counter() - t_start
            self._write_metrics()
            self.log.flush()
        if self.episode >= target:
            return self._result()
        fpb = int(t.frames_per_batch)
        n_envs = int(cfg.env.num_envs) if str(cfg.env.backend) == "batched" else 1
        init_random = max(0, int(t.init_random_frames) - self.frames)
        collector = Collector(learner.env, learner.exploration, frames_per_batch=fpb, total_frames=-1,
                              init_random_frames=init_random if init_random > 0 else None)
        self._restore_rng(collector)  # a resumed run: after everything that draws was built
        set_threads(self.num_threads)  # again: building the collector ran the kernel
        bar = tqdm(total=target, initial=self.episode, desc="train", unit="ep", disable=not t.progress, dynamic_ncols=True)
        done_key = ("next", "done")
        # Steps and updates of each vehicle's running episode (vehicles run their own episodes).
        episode_frames = np.zeros(n_envs, dtype=np.int64)
        episode_t0 = time.perf_counter()
        losses: list[tuple[float, float]] = []
        episode_updates = 0
        try:
            for batch in collector:
                n = batch.numel()
                batch = batch.reshape(n_envs, -1)  # [vehicles, steps]; the pettingzoo backend has one vehicle
                steps = batch.shape[1]
                frames_before = self.frames
                self.buffer.extend(batch.select(*keys.replay).reshape(-1))
                self.frames += n
                learner.anneal_noise(self.frames)
                learner.anneal_lr(self.frames)
                if t.update_schedule == "step":
                    if t.updates_per_batch is not None:
                        k = int(t.updates_per_batch)
                    else:
                        self._update_credit += n * float(t.updates_per_frame)
                        k = int(self._update_credit)
                        self._update_credit -= k
                    n_done = self._do_updates(k, losses)
                    episode_updates += n_done
                    self._check_finite(batch, losses, n_done)
                validated = False  # in this batch (at most one validation a batch)
                dones = batch.get(done_key).reshape(n_envs, steps, -1).any(-1)
                ends = sorted((int(j), int(i)) for i, j in dones.nonzero().tolist())  # (step, vehicle), time order
                last_end = np.full(n_envs, -1, dtype=np.int64)
                final = False
                for j, group in itertools.groupby(ends, key=lambda e: e[0]):
                    # Episodes that end at the same step (the batched backend's vehicles run in step)
                    # form one group: one TensorBoard point, one metrics.json write, one checkpoint.
                    episode_before = self.episode
                    records = []
                    for _, i in group:
                        ep_frames = int(episode_frames[i]) + j - int(last_end[i])
                        last_end[i] = j
                        episode_frames[i] = 0
                        if t.update_schedule == "episode":
                            n_done = self._do_updates(round(ep_frames * float(t.updates_per_frame)), losses)
                            episode_updates += n_done
                            self._check_finite(batch, losses, n_done)
                        self.episode += 1
                        now = time.perf_counter()
                        self.computation_time_s = base_time + now - t_start
                        rec = self._episode_record(batch[i, j].get("next"), ep_frames, losses, episode_updates,
                                                   now - episode_t0, frames_before + (j + 1) * n_envs)
                        self.history.append(rec)
                        records.append(rec)
                        if self.episode >= target:
                            break
                    final = self.episode >= target
                    self._log_episode(records[0] if len(records) == 1 else _mean_record(records))
                    if final or _crossed(episode_before, self.episode, int(t.eval_every)):
                        self.validate(self.episode)
                        validated = True
                        self.computation_time_s = base_time + time.perf_counter() - t_start
                    if final:
                        self._final_evaluation()
                        self.computation_time_s = base_time + time.perf_counter() - t_start
                    self.log.flush()
                    self._write_metrics()
                    if final or _crossed(episode_before, self.episode, int(t.checkpoint_every)):
                        self._save_checkpoint()
                    bar.update(len(records))
                    rec = records[-1]
                    bar.set_postfix(reward=f"{rec.reward_total:.0f}", fuel=f"{rec.fuel_corrected_l_per_100km:.2f}",
                                    soc=f"{rec.soc_end:.3f}")
                    losses, episode_updates = [], 0
                    episode_t0 = time.perf_counter()
                    if final:
                        break
                if final:
                    break
                if not validated and _crossed(frames_before, self.frames, int(t.eval_every_frames)):
                    self.validate(self.episode)  # between episode ends: more candidates for the selection
                    self.computation_time_s = base_time + time.perf_counter() - t_start
                episode_frames += steps - 1 - last_end
                if self._stop_signal is not None:
                    self._interrupt()
        finally:
            collector.shutdown()
            bar.close()
            self.log.flush()
        self.computation_time_s = base_time + time.perf_counter() - t_start
        self.status = "done"
        self._write_metrics()
        self._save_checkpoint()
        self.log.close()
        return self._result()

    def _final_evaluation(self) -> None:
        """The test cycles for the last policy and for the kept (best-validated) one."""
        self.eval_last = self.evaluate(self.episode, tag="eval_last")
        assert self.best is not None  # validate(0) ran before training
        self.eval_best = self.evaluate(self.episode, actor_state=self.best["actor"], tag="eval",
                                       soc_ref_shift=float(self.best.get("ref_shift", 0.0)))
        final: dict[str, float | None] = {}
        if self.cfg.trainer.compare_baselines:
            t0 = time.perf_counter()
            self.eval_gaps = same_soc_gaps(self.eval_best, self.eval_soc, self.simulator)
            self.time_eval_s += time.perf_counter() - t0
            final.update({f"final/{c}/gap_to_dp_same_soc_pct": g for c, g in self.eval_gaps.items()})
        for c, m in self.eval_best.items():
            final.update({f"final/{c}/{k}": m[k] for k in HPARAM_METRICS if k in m})
        final["final/convergence_episode"] = self._metrics()["convergence_episode"]
        self.log.hparams_end(final, self.episode)

    def _result(self) -> TrainResult:
        m = self._metrics()
        return TrainResult(run_dir=self.run_dir, episodes=self.episode, frames=self.frames,
                           computation_time_s=self.computation_time_s, convergence_episode=m["convergence_episode"],
                           eval=self.eval_best or self.eval_last, eval_start=self.eval_start,
                           eval_last=self.eval_last, best_episode=m["best_episode"], history=list(self.history),
                           system=str(self.cfg.agent.system), eval_initial_soc=self.eval_soc,
                           vehicle_name=str(self.cfg.vehicle.name), gap_to_dp_same_soc_pct=dict(self.eval_gaps))
