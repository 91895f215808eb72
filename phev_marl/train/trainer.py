"""The training loop: collect, learn, evaluate, log, checkpoint, resume.

One :class:`Trainer` owns a run directory (Hydra's run dir). It collects transitions with TorchRL's
:class:`~torchrl.collectors.Collector` running the exploration policy (actor + OU noise), stores them
in a ``TensorDictReplayBuffer``, and updates actor and critic with ``DDPGLoss`` either after every
collected batch (``trainer.update_schedule=step``) or all at once when an episode ends
(``episode``, the paper's outer loop). The deterministic policy is evaluated through
``phev_marl.sim.simulate`` (the same physics) before training, every ``trainer.eval_every``
episodes and at the end.

Per finished episode, in this order: TensorBoard scalars, flush, ``metrics.json``, checkpoint (at the
end of the batch, after its validations, so that a resume continues the validation schedule). A
run killed at any point keeps everything it flushed; ``trainer.resume=true`` restarts from the last
checkpoint and tells TensorBoard to drop events logged after it (``purge_step``), so the logged
episodes continue with no gap and no duplicate.

Run directory layout::

    config.yaml              the resolved config
    .hydra/                  Hydra's config.yaml, hydra.yaml, overrides.yaml
    tb/                      TensorBoard event files
    checkpoints/last.pt      networks, targets, optimisers, OU state, RNG states, counters, history,
                             the running episodes and the batch in progress (train.resume_state)
    checkpoints/replay.pt    the replay buffer (trainer.save_replay_buffer=true)
    metrics.json             computation_time_s, convergence_episode, eval, history
    .lock                    while a training owns the run dir: its pid, host, start (train.lock)

The loop's parts live beside it: :mod:`~phev_marl.train.selection` (validation and the kept policy),
:mod:`~phev_marl.train.checkpoint` (run-dir checks, checkpoint, random states, resume),
:mod:`~phev_marl.train.resume_state` (what a resume continues from),
:mod:`~phev_marl.train.episodes` (episode ends and records), :mod:`~phev_marl.train.guards` (the NaN
guard), :mod:`~phev_marl.train.signals` (SIGINT/SIGTERM), :mod:`~phev_marl.train.lock` (one training
per run dir), :mod:`phev_marl.threads` (CPU threads) and
:mod:`~phev_marl.train.results` (the result and its tables). :mod:`~phev_marl.train.callbacks` hooks
code into the loop without changing it (``Trainer(..., callbacks=[...])``).

Example:
    >>> from phev_marl.train.config import default_config
    >>> cfg = default_config()
    >>> cfg.trainer.episodes, cfg.trainer.max_episode_steps = 1, 50
    >>> result = Trainer(cfg, "/tmp/phev_doctest_run").train()  # doctest: +SKIP
"""

from __future__ import annotations

import json
import random
import time
import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector

from phev_marl._io import atomic_write_bytes as _atomic_write
from phev_marl.sim import simulate
from phev_marl.sim.core import Simulator
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.threads import AUTO_THREADS, check_threads, resolve_threads, set_threads  # noqa: F401 - re-exported
from phev_marl.train.baselines import same_soc_gaps
from phev_marl.train.callbacks import Callback, Callbacks, ProgressBar
from phev_marl.train.checkpoint import (RESUME_FREE_KEYS, TrainerError, check_start, env_core,  # noqa: F401
                                        load_replay, restore_rng, rng_state, save)
from phev_marl.train.config import ConfigError, flatten, to_container
from phev_marl.train.episodes import EpisodeEnds, EpisodeRecord, episode_record, episode_scalars, mean_record
from phev_marl.train.guards import NonFiniteError, check_finite
from phev_marl.train.learners import build_learner
from phev_marl.train.lock import RunDirLocked, RunLock
from phev_marl.train.logging import RunLogger, eval_figure
from phev_marl.train.policy import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointError, checkpoint_path,
                                    controller_from_learner, load_learner_state, summary_of)
from phev_marl.train.resume_state import RESUME_STATE_KEY, OpenBatch, capture, restore
from phev_marl.train.resume_state import check as check_resume_state  # beside checkpoint.check_start's checks
from phev_marl.train.results import (CONVERGENCE_CRITERION, HPARAM_METRICS, TrainResult, convergence_episode,
                                     hparam_metrics)
from phev_marl.train.rundir import CHECKPOINT_DIR, CONFIG_FILE, METRICS_FILE, checkpoint_path
from phev_marl.train.selection import SELECTION_RULE, SOC_ERROR_LIMIT_PCT, Selection, selection_key  # noqa: F401
from phev_marl.train.signals import SignalStop, StopSignal, TrainingInterrupted

# Also importable from here, as before the loop's parts had their own modules: resolve_threads,
# set_threads (phev_marl.threads), selection_key, SOC_ERROR_LIMIT_PCT (train.selection), RESUME_FREE_KEYS.
__all__ = ["HPARAM_METRICS", "Callback", "EpisodeRecord", "NonFiniteError", "RunDirLocked", "TrainResult", "Trainer",
           "TrainerError",
           "TrainingInterrupted", "convergence_episode", "hparam_metrics", "same_soc_gaps"]


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether the count passed a multiple of ``every`` going from ``before`` to ``after``."""
    return every > 0 and after // every > before // every


class Trainer:
    """Train one DDPG system into a run directory.

    Args:
        cfg: the composed, validated config (``DictConfig`` of :class:`TrainConfig`).
        run_dir: the run directory (created).
        hydra_cfg: Hydra's config of this job, to write ``.hydra/`` (None outside Hydra).
        callbacks: hooks into the loop (:class:`~phev_marl.train.callbacks.Callback`), after the
            progress bar, in order.

    Raises:
        TrainerError: ``trainer.resume=true`` without ``checkpoints/last.pt`` in ``run_dir``, or a
            run directory that already holds a run and ``trainer.resume=false``.
        RunDirLocked: another training owns ``run_dir`` (its ``.lock``: :mod:`~phev_marl.train.lock`);
            nothing in the run directory was read or written.
        ConfigError: ``trainer.num_threads`` above the cores this process may use.
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path, hydra_cfg: Any = None,
                 callbacks: Sequence[Callback] = ()) -> None:
        if not isinstance(cfg, DictConfig):
            cfg = OmegaConf.structured(cfg)
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        # One training owns the run dir: the lock comes before any check or write in it (train.lock).
        self._lock = RunLock(self.run_dir)
        self._lock.acquire()
        weakref.finalize(self, self._lock.release)  # a Trainer that never trains gives it back when dropped
        try:
            self._build(hydra_cfg, callbacks)
        except BaseException:
            self._lock.release()
            raise

    def _build(self, hydra_cfg: Any, callbacks: Sequence[Callback]) -> None:
        cfg = self.cfg
        t = cfg.trainer
        # Everything is checked before anything is written: a rejected resume leaves the run untouched.
        saved = check_start(cfg, self.run_dir)
        self.num_threads = check_threads("trainer.num_threads", resolve_threads(t.num_threads), error=ConfigError)

        set_threads(self.num_threads)
        seed = int(cfg.seed)
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

        self.vehicle = load_vehicle(str(cfg.vehicle.name))
        self.simulator = Simulator(self.vehicle)
        self.learner = build_learner(cfg, seed=seed, vehicle=self.vehicle)
        self.buffer = self.learner.make_replay_buffer(int(cfg.agent.buffer_size))
        self.eval_soc = float(t.eval_initial_soc if t.eval_initial_soc is not None else cfg.env.initial_soc)
        self.selection = Selection(t)
        self._n_envs = int(cfg.env.num_envs) if str(cfg.env.backend) == "batched" else 1

        self.episode = 0
        self.frames = 0
        self.updates = 0
        self.computation_time_s = 0.0
        self.time_update_s = 0.0   # gradient updates (replay sampling included)
        self.time_eval_s = 0.0     # deterministic evaluations
        self.status: str = "running"
        self.error: str | None = None
        self.history: list[EpisodeRecord] = []
        self.eval_start: dict[str, dict[str, float]] = {}
        self.eval_last: dict[str, dict[str, float]] = {}
        self.eval_best: dict[str, dict[str, float]] = {}
        self.eval_gaps: dict[str, float] = {}  # the kept policy's same-SoC gap to DP per test cycle, %
        self._update_credit = 0.0
        # The selection a continued run goes on from when it differs from this run's own: set where the
        # run ends with a validation only because it ends there (an uninterrupted run would not validate).
        self._resume_selection: dict[str, Any] | None = None
        self._batch_ends_left = 0  # episode ends of the current batch not yet closed (a run's last batch)
        self._open: OpenBatch | None = None  # the batch whose episode ends are being closed
        self._collector: Collector | None = None
        # What a checkpoint written where the run reached its target continues from (train.resume_state),
        # taken there, before the validation and evaluation a longer run would not run.
        self._held: dict[str, Any] | None = None
        self._resume_state: dict[str, Any] | None = None  # a resumed run's, put back once the collector is built
        self._resumed = False
        self._saved_rng: dict[str, Any] | None = None
        self._stop = StopSignal()
        self._t_start = self._base_time = 0.0  # this process's start of training, and the time trained before it
        self._ends = EpisodeEnds(self._n_envs)  # steps of each vehicle's running episode (its own episodes)
        self._losses: list[tuple[float, float]] = []  # of the updates since the last episode end
        self._round_updates = 0
        self._episode_t0 = 0.0
        self.callbacks = Callbacks(self, [ProgressBar(bool(t.progress)), *callbacks])
        if saved is not None:  # the networks and the replay buffer are read and checked before any write
            try:
                self._load_checkpoint(saved)
            except TrainerError:
                raise
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise TrainerError(f"cannot resume: checkpoint {checkpoint_path(self.run_dir)} has a missing or damaged "
                                   f"entry ({type(exc).__name__}: {exc}); restore it or retrain. Nothing was "
                                   "written.") from None
            self._resumed = True
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / CHECKPOINT_DIR).mkdir(exist_ok=True)
        self._write_config(hydra_cfg)
        enabled = cfg.logger.backend == "tensorboard"
        self.log = RunLogger(self.run_dir, str(cfg.logger.log_dir), purge_step=self.episode + 1 if self._resumed else None,
                             enabled=enabled)
        if enabled and cfg.logger.hparams:
            self.log.hparams(flatten(to_container(cfg)), hparam_metrics(cfg), resumed=self._resumed)

    @property
    def best(self) -> dict[str, Any] | None:
        """The kept (best-validated) policy: episode, score, actor weights, cases, ref_shift (:class:`Selection`)."""
        return self.selection.best

    @property
    def eval_history(self) -> list[dict[str, Any]]:
        """Every validation so far (``metrics.json`` ``validation_history``)."""
        return self.selection.history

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
        best = self.best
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
            "best_episode": None if best is None else best["episode"],
            "best_validation": None if best is None else best["cases"],
            "best_ref_shift": None if best is None else float(best.get("ref_shift", 0.0)),
            "selection_rule": SELECTION_RULE,
            "validation_history": self.eval_history,
            "history": [h.to_dict() for h in self.history],
        }

    def _write_metrics(self) -> None:
        _atomic_write(self.run_dir / METRICS_FILE, json.dumps(self._metrics(), indent=1).encode())

    def _save_checkpoint(self) -> None:
        keep_buffer = bool(self.cfg.trainer.save_replay_buffer)
        resume = dict(self._held if self._held is not None else self._capture())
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
            # The validation history and kept policy (weights, target) a resumed run continues with: this
            # run's, less a validation it ran only because it ended here (train.selection.Selection.state).
            "resume_selection": (self._resume_selection if self._resume_selection is not None
                                 else self.selection.state()),
            # The running episodes, the collector's carrier and the open batch are saved (resume_state):
            # with the replay buffer, a resume continues bit for bit from any episode.
            "exact_resume": keep_buffer,
            "rng": resume.pop("rng"),
            RESUME_STATE_KEY: resume,
        }
        save(self.run_dir, state, self.buffer if keep_buffer else None)

    def _load_checkpoint(self, state: dict[str, Any]) -> None:
        """Counters, networks, history and the replay buffer from a checked checkpoint. The random
        states are restored later (:func:`~phev_marl.train.checkpoint.restore_rng`), once everything
        that draws has been built."""
        try:
            load_learner_state(self.learner, state, checkpoint_path(self.run_dir))
        except CheckpointError as exc:
            raise TrainerError(f"cannot resume: {exc}") from None
        self.episode = int(state["episode"])
        self.frames = int(state["frames"])
        self.updates = int(state["updates"])
        self._update_credit = float(state.get("update_credit", 0.0))
        self.computation_time_s = float(state["computation_time_s"])
        self.time_update_s = float(state.get("time_update_s", 0.0))
        self.time_eval_s = float(state.get("time_eval_s", 0.0))
        self.history = [EpisodeRecord(**h) for h in state["history"]]
        self.eval_start = dict(state["eval_start"])
        self.eval_last = dict(state["eval_last"])
        self.eval_best = dict(state.get("eval_best") or {})
        own = {"history": state["eval_history"], "best": state.get("best")}
        go_on = state.get("resume_selection")  # absent in checkpoints of earlier versions
        # A run that trains on continues the schedule's selection; one with nothing left to train keeps its own.
        self.selection.load_state(go_on if go_on is not None and self.episode < int(self.cfg.trainer.episodes) else own)
        self._saved_rng = state["rng"]
        self._resume_state = state.get(RESUME_STATE_KEY)  # absent in checkpoints of earlier versions
        if self._resume_state is not None:
            check_resume_state(self._resume_state, self.learner, self._n_envs)
        load_replay(self.buffer, self.run_dir, state, bool(self.cfg.trainer.save_replay_buffer), self.episode)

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
        self.callbacks.on_evaluation_end(tag, results)
        return results

    def validate(self, step: int) -> dict[str, dict[str, float]]:
        """Score the current deterministic policy (the averaged actor with ``agent.policy_ema_tau > 0``)
        on the validation cases (the training distribution: ``trainer.validation_cycles`` x
        ``trainer.validation_socs``), each at its best target of ``trainer.validation_ref_shifts``, and
        keep it if it beats the best so far (:func:`~phev_marl.train.selection.selection_key`); the kept
        policy keeps its shift (``best["ref_shift"]``), which ``evaluate``, ``load_controller`` and the
        exports apply. Returns the cases at that target."""
        t0 = time.perf_counter()
        policy = self.learner.policy_state()  # the averaged actor (agent.policy_ema_tau > 0), else None: the online one
        result = self.selection.run(self._controller, policy, self.simulator)
        self.log.scalars(result.scalars(self.selection.shifts.size, bool(self.cfg.logger.per_case_scalars)), step)
        kept = self.selection.record(step, self.frames, result, lambda: policy if policy is not None else {
            k: v.detach().clone() for k, v in self.learner.actor_net.state_dict().items()})
        self.time_eval_s += time.perf_counter() - t0
        self.callbacks.on_validation_end(step, result.cases, kept)
        return result.cases

    def _final_evaluation(self) -> None:
        """The test cycles for the last policy and for the kept (best-validated) one."""
        self.eval_last = self.evaluate(self.episode, tag="eval_last")
        best = self.best
        assert best is not None  # validate(0) ran before training
        self.eval_best = self.evaluate(self.episode, actor_state=best["actor"], tag="eval",
                                       soc_ref_shift=float(best.get("ref_shift", 0.0)))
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

    # -- training -----------------------------------------------------------------------------------

    def train(self) -> TrainResult:
        """Run (or continue) training to ``trainer.episodes`` episodes; returns the result.

        Every artefact is on disk as soon as its episode ends (see the module docstring).
        ``metrics.json`` says ``status``: ``running`` while it trains, ``done`` at the end, ``failed``
        (with ``error``) if it raised; a killed run stays ``running``. SIGINT and SIGTERM stop it after
        the current round of updates (:mod:`~phev_marl.train.signals`).
        """
        self._lock.acquire()  # held since __init__, unless an earlier train() gave it back
        try:
            return self._train_locked()
        finally:
            self._lock.release()  # every way out: done, an error, SIGINT/SIGTERM, a second signal

    def _train_locked(self) -> TrainResult:
        self.status, self.error = "running", None
        with self._stop:
            try:
                return self._train()
            except TrainingInterrupted:
                raise
            except KeyboardInterrupt as exc:  # a second signal: stop at once; the files on disk are whole
                self.status, self.error = "interrupted", "stopped at once by a second signal (no new checkpoint)"
                if isinstance(exc, SignalStop):
                    exc.detail = self._resume_hint()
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

    def _train(self) -> TrainResult:
        self._t_start, self._base_time = time.perf_counter(), self.computation_time_s
        if not self._resumed:
            self.eval_start = self.evaluate(0)
            self.eval_last = self.eval_start
            self.validate(0)
            self._tick()
            self._write_metrics()
            self.log.flush()
        if self.episode >= int(self.cfg.trainer.episodes):
            return self._result()
        collector = self._start_collector()
        try:
            self.callbacks.on_train_start()
            # A run resumed from a checkpoint written in the middle of a batch first closes its other ends.
            if self._open is None or not self._close_batch():
                for batch in collector:
                    if self._on_batch(batch):
                        break
        finally:
            collector.shutdown()
            self.callbacks.on_train_end()
            self.log.flush()
        self._tick()
        self.status = "done"
        self._write_metrics()
        self._save_checkpoint()
        self.log.close()
        return self._result()

    def _resume_hint(self) -> str:
        """Where a run stopped at once can go on from (its last checkpoint on disk)."""
        if not checkpoint_path(self.run_dir).is_file():
            return f"no checkpoint in {self.run_dir} yet"
        return (f"{self.run_dir} keeps its last checkpoint; continue with the same command plus trainer.resume=true "
                f"hydra.run.dir={self.run_dir}")

    def _tick(self) -> None:
        """Bring ``computation_time_s`` up to now (this process's time plus a resumed run's before it)."""
        self.computation_time_s = self._base_time + time.perf_counter() - self._t_start

    def _start_collector(self) -> Collector:
        t = self.cfg.trainer
        init_random = max(0, int(t.init_random_frames) - self.frames)
        collector = Collector(self.learner.env, self.learner.exploration, frames_per_batch=int(t.frames_per_batch),
                              total_frames=-1, init_random_frames=init_random if init_random > 0 else None)
        self._collector = collector
        self._ends = EpisodeEnds(self._n_envs)
        self._losses, self._round_updates = [], 0
        if self._saved_rng is not None:  # a resumed run: after everything that draws was built
            restore_rng(self._saved_rng, self.learner, collector, replay_reset=self._resume_state is None)
            self._saved_rng = None
        if self._resume_state is not None:  # the running episodes, the carrier, the open batch
            r = restore(self._resume_state, self.learner, collector, self._ends)
            self._open, self._batch_ends_left = r.open_batch, r.batch_ends_left
            self._losses, self._round_updates = r.losses, r.round_updates
            self._resume_state = None
        set_threads(self.num_threads)  # again: building the collector ran the kernel
        self._episode_t0 = time.perf_counter()
        return collector

    def _capture(self, open_batch: OpenBatch | None = None, keep_losses: bool = True, carry: int = 0
                 ) -> dict[str, Any]:
        """What the next step continues from (train.resume_state) and the random states, now; ``carry``:
        as after the running episodes took the open batch's ``carry`` steps (:meth:`EpisodeEnds.carry`)."""
        assert self._collector is not None  # a checkpoint is written only while the collector runs
        ends = self._ends
        if carry:
            ends = EpisodeEnds(self._n_envs)
            ends.load_state_dict(self._ends.state_dict())
            ends.carry(carry)
        state = capture(self.learner, self._collector, ends, batch_ends_left=self._batch_ends_left,
                        losses=self._losses if keep_losses else [],
                        round_updates=self._round_updates if keep_losses else 0, open_batch=open_batch)
        state["rng"] = rng_state(self.learner)
        return state

    def _on_batch(self, batch: Any) -> bool:
        """One collected batch: store it, update (``step`` schedule), close the episodes that end in it,
        validate between episode ends (``trainer.eval_every_frames``). Returns whether training is done."""
        t = self.cfg.trainer
        n = batch.numel()
        batch = batch.reshape(self._n_envs, -1)  # [vehicles, steps]; the pettingzoo backend has one vehicle
        frames_before = self.frames
        self.buffer.extend(batch.select(*self.learner.keys.replay).reshape(-1))
        self.frames += n
        self.learner.anneal_noise(self.frames)
        self.learner.anneal_lr(self.frames)
        self.callbacks.on_batch_collected(batch)
        if t.update_schedule == "step":
            self._update(batch, self._step_updates(n))
        dones = batch.get(("next", "done")).reshape(self._n_envs, batch.shape[1], -1).any(-1)
        self._batch_ends_left = int(dones.sum())
        self._open = OpenBatch(batch, dones, frames_before)
        return self._close_batch()

    def _close_batch(self) -> bool:
        """Close the episode ends of the open batch (from its first one not yet closed), validate between
        episode ends (``trainer.eval_every_frames``), checkpoint. Returns whether training is done."""
        ob = self._open
        assert ob is not None
        closed = int(ob.dones.sum()) - self._batch_ends_left  # before a checkpoint that cut this batch
        for j, vehicles in self._ends.groups(ob.dones, closed):
            final, validated_now, due = self._end_episodes(ob.batch, j, vehicles, ob.frames_before, ob.validated,
                                                           ob.group_start)
            ob.group_start = None
            # (at most one validation a batch)
            ob.validated, ob.checkpoint = ob.validated or validated_now, ob.checkpoint or due
            if final:
                return True
        if not ob.validated and _crossed(ob.frames_before, self.frames, int(self.cfg.trainer.eval_every_frames)):
            self.validate(self.episode)  # between episode ends: more candidates for the selection
            self._tick()
        self._ends.carry(ob.steps)
        self._open = None
        if ob.checkpoint:  # after the batch's validations: a resume goes on with the same schedule and history
            self._save_checkpoint()
        if self._stop.signum is not None:
            self._interrupt()
        return False

    def _step_updates(self, frames: int) -> int:
        """Updates due after a batch of ``frames`` (``trainer.updates_per_batch``, or per frame with credit)."""
        t = self.cfg.trainer
        if t.updates_per_batch is not None:
            return int(t.updates_per_batch)
        self._update_credit += frames * float(t.updates_per_frame)
        k = int(self._update_credit)
        self._update_credit -= k
        return k

    def _update(self, batch: Any, n: int) -> None:
        """Up to ``n`` gradient updates, then the NaN guard on them and on ``batch``'s actions."""
        n_done = self._do_updates(n, self._losses)
        self._round_updates += n_done
        where = f"episode {self.episode + 1}, frame {self.frames}, update {self.updates}"
        check_finite(self.learner, batch, self._losses[len(self._losses) - n_done:], where)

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
        self.callbacks.on_train_step(losses[-n:])
        return n

    def _end_episodes(self, batch: Any, j: int, vehicles: Iterator[int], frames_before: int,
                      validated_before: bool, group_start: int | None = None) -> tuple[bool, bool, bool]:
        """The episodes of ``vehicles`` that end at step ``j`` of ``batch``: one TensorBoard point, one
        ``metrics.json`` write for them all (the batched backend's vehicles run in step), and the
        checkpoint at the end of training. ``validated_before``: a validation ran earlier in this batch;
        ``group_start``: the episode count before this group, of which a checkpoint closed the first
        ones (None: all of ``vehicles`` are the group). Returns (training is done, a validation ran, a
        checkpoint is due at the end of the batch)."""
        t = self.cfg.trainer
        target = int(t.episodes)
        episode_before = self.episode if group_start is None else group_start
        records = self.history[episode_before:self.episode]  # closed before the checkpoint that cut the group
        for i in vehicles:
            ep_frames = self._ends.close(i, j)
            self._batch_ends_left -= 1
            if t.update_schedule == "episode":
                self._update(batch, round(ep_frames * float(t.updates_per_frame)))
            self.episode += 1
            now = time.perf_counter()
            self.computation_time_s = self._base_time + now - self._t_start
            rec = episode_record(self.learner, self.vehicle, batch[i, j].get("next"), episode=self.episode,
                                 frames_in_episode=ep_frames, losses=self._losses, n_updates=self._round_updates,
                                 wall_s=now - self._episode_t0, frames_total=frames_before + (j + 1) * self._n_envs,
                                 wall_time_s=self.computation_time_s)
            self.history.append(rec)
            records.append(rec)
            if self.episode >= target:
                break
        final = self.episode >= target
        rest = list(vehicles) if final else []  # this group's ends past the target: a longer run closes them here
        self.log.scalars(episode_scalars(mean_record(records), self.updates), self.episode)
        # A longer run validates (and owes a checkpoint) after the whole group.
        scheduled = not rest and _crossed(episode_before, self.episode, int(t.eval_every))
        due = not rest and _crossed(episode_before, self.episode, int(t.checkpoint_every))
        if final and not scheduled:
            # Also scheduled here: the frames' validation after this batch's episode ends, if none ran
            # earlier in the batch (and every end of the batch was closed, as a longer run would).
            scheduled = (not validated_before and self._batch_ends_left == 0
                         and _crossed(frames_before, self.frames, int(t.eval_every_frames)))
            if not scheduled:  # this validation is the run's end only: a longer run goes on without it
                self._resume_selection = self.selection.state()
        if scheduled:
            self.validate(self.episode)
            self._tick()
        if final:
            # What a longer run goes on from: here, before the validation and evaluation of the run's end.
            ob = self._open
            assert ob is not None
            if self._batch_ends_left > 0:  # the batch with its other ends
                self._held = self._capture(OpenBatch(
                    ob.batch, ob.dones, ob.frames_before, validated=ob.validated or scheduled,
                    checkpoint=ob.checkpoint or due, group_start=episode_before if rest else None),
                    keep_losses=bool(rest))
            else:  # every end closed (and its validations run): the end of the batch, as its checkpoint holds
                self._held = self._capture(keep_losses=False, carry=ob.steps)
            if not scheduled:
                self.validate(self.episode)
                self._tick()
            self._final_evaluation()
            self._tick()
        self.log.flush()
        self._write_metrics()
        if final:
            self._save_checkpoint()
        self.callbacks.on_episodes_end(records)
        self._losses, self._round_updates = [], 0
        self._episode_t0 = time.perf_counter()
        return final, scheduled, not final and due

    def _interrupt(self) -> None:
        """Write the checkpoint and metrics of an interrupted run, then raise TrainingInterrupted."""
        signum = int(self._stop.signum)  # type: ignore[arg-type]
        self.status, self.error = "interrupted", f"{self._stop.name} after episode {self.episode}"
        self._save_checkpoint()
        self._write_metrics()
        self.log.flush()
        raise TrainingInterrupted(signum, self.run_dir, self.episode)

    def _result(self) -> TrainResult:
        m = self._metrics()
        return TrainResult(run_dir=self.run_dir, episodes=self.episode, frames=self.frames,
                           computation_time_s=self.computation_time_s, convergence_episode=m["convergence_episode"],
                           eval=self.eval_best or self.eval_last, eval_start=self.eval_start,
                           eval_last=self.eval_last, best_episode=m["best_episode"], history=list(self.history),
                           system=str(self.cfg.agent.system), eval_initial_soc=self.eval_soc,
                           vehicle_name=str(self.cfg.vehicle.name), gap_to_dp_same_soc_pct=dict(self.eval_gaps))
