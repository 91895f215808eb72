"""A run's checkpoint: the run-directory checks before a start, writing, reading back, and the random states.

``checkpoints/last.pt`` holds the networks, targets, optimisers, OU state, counters, history, the
selection a continued run goes on with (``resume_selection``: validation history, kept policy and its
target), the random states of torch, numpy, Python and every vehicle's episode generator, and what
the next step continues from (``resume_state``, :mod:`phev_marl.train.resume_state`: the running
episodes, the collector's carrier, the batch in progress); ``checkpoints/replay.pt`` the replay
buffer (``trainer.save_replay_buffer=true``). Both are written through the one atomic writer
(:func:`phev_marl._io.atomic_write_bytes`), the buffer first, so a kill leaves a whole pair.
The checkpoint carries the SHA-256 of its payload (:mod:`phev_marl.train.integrity`) and of the
replay file's bytes (``replay_sha256``), both checked when they are read. A resume
(:func:`check_start`, :func:`load_replay`) reads and checks the checkpoint and the buffer before
anything is written;
:func:`restore_rng` then puts the random states back once everything that draws has been built, and
:func:`phev_marl.train.resume_state.restore` the running episodes, so that a resume continues bit for
bit from any checkpoint (a checkpoint of an earlier version without ``resume_state``: from one taken
at the start of every vehicle's episode).

Example:
    >>> check_start(cfg, "outputs/train/run")  # doctest: +SKIP
    None
"""

from __future__ import annotations

import hashlib
import io
import random
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from phev_marl._io import atomic_write_bytes
from phev_marl.train.config import flatten, to_container
from phev_marl.train.integrity import with_integrity
from phev_marl.train.policy import CheckpointError, read_checkpoint
from phev_marl.train.rundir import CHECKPOINT_DIR, checkpoint_path, start_problem

__all__ = ["REPLAY_NAME", "RESUME_FREE_KEYS", "TrainerError", "check_start", "env_core", "load_replay",
           "restore_rng", "rng_state", "save"]

REPLAY_NAME = "replay.pt"
"""The replay buffer's file in ``checkpoints/``."""

RESUME_FREE_KEYS: tuple[str, ...] = (
    "trainer.episodes", "trainer.resume", "trainer.progress", "trainer.num_threads", "trainer.checkpoint_every",
    "trainer.compare_baselines", "trainer.save_replay_buffer", "run_name",
)
"""Config keys a resumed run may change (``logger.*`` too); every other key must equal the run's, so
that the continued run is the one that was started."""


class TrainerError(ValueError):
    """The run cannot start (e.g. ``trainer.resume=true`` without a checkpoint); names what to fix."""


def check_start(cfg: Any, run_dir: str | Path) -> dict[str, Any] | None:
    """Check that ``run_dir`` fits ``trainer.resume`` and return the checkpoint to resume from (None
    for a new run). Nothing is written: a rejected resume leaves the run untouched.

    Raises:
        TrainerError: ``trainer.resume=true`` without ``checkpoints/last.pt``; a run directory that
            already holds a run and ``trainer.resume=false``; a checkpoint that is unreadable, foreign,
            of another version or system, of a config that differs in a key other than
            :data:`RESUME_FREE_KEYS` / ``logger.*``, or of more episodes than ``trainer.episodes``.
    """
    problem = start_problem(run_dir, bool(cfg.trainer.resume))
    if problem is not None:
        raise TrainerError(problem)
    return _check_resume(cfg, checkpoint_path(run_dir)) if cfg.trainer.resume else None


def _check_resume(cfg: Any, ckpt: Path) -> dict[str, Any]:
    try:
        state = read_checkpoint(ckpt, system=str(cfg.agent.system))
    except CheckpointError as exc:
        raise TrainerError(f"cannot resume: {exc}") from None
    old = flatten(state.get("config") or {})
    new = flatten(to_container(cfg))
    free = lambda k: k in RESUME_FREE_KEYS or k.startswith("logger.")  # noqa: E731
    diff = sorted(k for k in set(old) | set(new) if not free(k) and old.get(k, "<absent>") != new.get(k, "<absent>"))
    if diff:
        shown = ", ".join(f"{k}: run {old.get(k, '<absent>')!r} vs now {new.get(k, '<absent>')!r}" for k in diff[:6])
        raise TrainerError(f"cannot resume {ckpt}: the config differs from the run's in {len(diff)} key(s) ({shown}"
                           f"{', ...' if len(diff) > 6 else ''}); resume with the run's own config (its "
                           "config.yaml) or start a new run dir. Nothing was written.")
    done = int(state["episode"])
    if int(cfg.trainer.episodes) < done:
        raise TrainerError(f"cannot resume {ckpt}: the run already trained {done} episodes, more than "
                           f"trainer.episodes={int(cfg.trainer.episodes)}; set trainer.episodes >= {done}. "
                           "Nothing was written.")
    return state


def _atomic_torch_save(obj: Any, path: Path) -> bytes:
    """``torch.save`` through the one atomic writer (phev_marl._io): a kill leaves the old or the new file.
    Returns the bytes written."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return data


def save(run_dir: Path, state: dict[str, Any], buffer: Any = None) -> None:
    """Write ``state`` to ``checkpoints/last.pt``, after the replay ``buffer`` (if given) to ``replay.pt``:
    a checkpoint never points past its buffer. The checkpoint records the replay file's SHA-256
    (``replay_sha256``) and its own payload's (``integrity``, :func:`~phev_marl.train.integrity.with_integrity`)."""
    state = dict(state)
    if buffer is not None:
        data = _atomic_torch_save(buffer.state_dict(), run_dir / CHECKPOINT_DIR / REPLAY_NAME)
        state["replay_sha256"] = hashlib.sha256(data).hexdigest()
    _atomic_torch_save(with_integrity(state), checkpoint_path(run_dir))


def load_replay(buffer: Any, run_dir: Path, state: dict[str, Any], save_replay_buffer: bool, episode: int) -> None:
    """Fill ``buffer`` from the run's ``replay.pt`` (with ``save_replay_buffer``); warn where the resume
    cannot continue bit for bit (a checkpoint in the middle of episodes, or no buffer).

    Raises:
        TrainerError: the replay file is unreadable, or differs from the one the checkpoint recorded
            (``replay_sha256``); it names the file and how to go on. Nothing is written.
    """
    replay = run_dir / CHECKPOINT_DIR / REPLAY_NAME
    exact = bool(state.get("exact_resume", False))
    if save_replay_buffer and replay.is_file():
        try:
            data = replay.read_bytes()
        except OSError as exc:
            raise TrainerError(f"cannot resume: the replay buffer {replay} cannot be read ({exc.strerror or exc}). "
                               "Nothing was written.") from None
        expected = state.get("replay_sha256")
        if expected is not None and hashlib.sha256(data).hexdigest() != expected:
            raise TrainerError(f"cannot resume: the replay buffer {replay} differs from the one checkpoint "
                               f"{checkpoint_path(run_dir)} was saved with (its sha256); it was altered, damaged or "
                               "is from another save. Delete it to resume with an empty buffer, or restore it. "
                               "Nothing was written.")
        try:
            buffer.load_state_dict(torch.load(io.BytesIO(data), map_location="cpu", weights_only=True))
        except Exception as exc:  # noqa: BLE001 - any failure to read it is a damaged file
            raise TrainerError(f"cannot resume: the replay buffer {replay} is unreadable ({type(exc).__name__}: "
                               f"{str(exc).splitlines()[0] if str(exc) else ''}); delete it to resume with an "
                               "empty buffer, or restore it. Nothing was written.") from None
    else:
        exact = False
    if not exact:
        if "resume_state" in state:  # it holds the running episodes (phev_marl.train.resume_state)
            why = ("the replay buffer was not saved (trainer.save_replay_buffer=false), so the run continues its "
                   "episodes with an empty buffer,")
        else:  # an earlier version's checkpoint, without the running episodes
            why = ("the checkpoint was taken in the middle of episodes or without the replay buffer "
                   "(trainer.save_replay_buffer=false), so the run continues from its networks")
        warnings.warn(f"resuming {run_dir} from episode {episode}: {why} but not bit for bit as an uninterrupted "
                      "run would.", stacklevel=3)


def env_core(learner: Any) -> Any:
    """The env core of the learner's env (the batched TorchRL env's, or the wrapped Python env's)."""
    base = learner.env.base_env
    if hasattr(base, "core"):
        return base.core
    env = base._env  # TorchRL's PettingZooWrapper / GymWrapper hold the Python env here
    return getattr(env, "unwrapped", env).core


def _env_rngs(learner: Any) -> list[np.random.Generator]:
    """The generators that draw the episodes (cycle order, initial SoC): one per vehicle of the batched
    env, or the one of the Python env under TorchRL's wrappers."""
    base = learner.env.base_env
    if hasattr(base, "vehicle_rngs"):
        return base.vehicle_rngs
    env = base._env
    return [getattr(env, "unwrapped", env).np_random]


def rng_state(learner: Any) -> dict[str, Any]:
    """The random states of torch, numpy, Python and the learner's env (now, and at its last reset)."""
    np_state = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "numpy": {"kind": np_state[0], "keys": torch.from_numpy(np_state[1].astype(np.int64)),
                      "pos": int(np_state[2]), "has_gauss": int(np_state[3]),
                      "cached_gaussian": float(np_state[4])},
            "python": random.getstate(),
            "env": [g.bit_generator.state for g in _env_rngs(learner)],
            "env_at_reset": list(env_core(learner).rng_state_at_reset)}


def _as_tuple(x: Any) -> Any:
    """``random.getstate()`` after a round trip through a checkpoint (nested lists back to tuples)."""
    return tuple(_as_tuple(v) for v in x) if isinstance(x, (list, tuple)) else x


def restore_rng(rng: dict[str, Any], learner: Any, collector: Any, replay_reset: bool = True) -> None:
    """Restore the random states :func:`rng_state` saved, after the collector was built (building it
    resets the env and runs the policy). ``replay_reset``: then replay the env's last reset so every
    vehicle starts the episode it was driving (a checkpoint without ``resume_state``, of an earlier
    version); else the env's generators are left to :func:`phev_marl.train.resume_state.restore`,
    which puts back the running episodes themselves."""
    torch.set_rng_state(rng["torch"])
    n = rng["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    random.setstate(_as_tuple(rng["python"]))
    if not replay_reset:
        return
    gens = _env_rngs(learner)
    at_reset = rng.get("env_at_reset") or []
    for g, st, st0 in zip(gens, rng["env"], at_reset + [None] * (len(gens) - len(at_reset))):
        g.bit_generator.state = st0 if st0 is not None else st
    collector.reset()
