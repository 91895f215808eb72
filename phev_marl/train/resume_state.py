"""What a resumed run continues from: the env's running episodes, the collector's carrier, the batch in progress.

A checkpoint can be written in three places: at the end of a batch (after its validations), on a
stop signal (at the end of the batch too), and where the run reaches ``trainer.episodes``, which may
be in the middle of a batch whose other vehicles' episode ends are not closed yet. Its
``resume_state`` entry holds everything the next step of training depends on besides the networks,
the optimisers, the replay buffer, the counters, the selection and the random states (written
beside it):

* ``env``: every vehicle's running episode (the view's ``episode_state``: the env core's packed state
  arrays and each vehicle's generator state, :meth:`phev_marl.envs.core.BatchedCore.state_dict`);
* ``collector``: the collector's carrier, the tensordict the next step starts from (last observation,
  the OU noise of every vehicle and agent, step counters, episode returns, ``is_init``), and its
  trajectory counter;
* ``episode_ends``, ``batch_ends_left``, ``losses``, ``round_updates``: the frames of each vehicle's
  running episode, the episode ends of the open batch not yet closed, the losses and updates since
  the last episode end (they go into the next episode's record);
* ``open_batch``: the batch whose episode ends are being closed (None at the end of a batch, and
  where the run reached its target with every end of the batch closed): its transitions, ``done``
  flags, frame count before it, whether it validated and owes a checkpoint, and the episode count at
  the start of a group of ends the checkpoint cut.

:func:`capture` takes the state, :func:`restore` puts it back into a freshly built learner and
collector, so that a run split at any episode gives the same episodes, selection and test results as
the uninterrupted run to the last digit (``tests/test_resume.py``). A checkpoint without the entry
(written by an earlier version) resumes as before: bit for bit only from the start of every
vehicle's episode (:func:`phev_marl.train.checkpoint.restore_rng`).

Example:
    >>> state = capture(learner, collector, ends, batch_ends_left=0, losses=[], round_updates=0)  # doctest: +SKIP
    >>> restore(state, learner, new_collector, new_ends)  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

from phev_marl.train.episodes import EpisodeEnds

__all__ = ["RESUME_STATE_KEY", "OpenBatch", "Restored", "capture", "check", "env_view", "restore", "td_from_state",
           "td_state"]

RESUME_STATE_KEY = "resume_state"
"""The checkpoint entry :func:`capture` fills."""


@dataclass
class OpenBatch:
    """A collected batch whose episode ends are being closed (``[vehicles, steps]``)."""

    batch: TensorDictBase
    dones: torch.Tensor  # [vehicles, steps]: an episode ends there
    frames_before: int  # the run's frames before this batch
    validated: bool = False  # a validation ran in this batch (one an uninterrupted run runs too)
    checkpoint: bool = False  # a checkpoint is due at the end of the batch
    group_start: int | None = None  # the episode count before the group of ends a checkpoint cut, else None

    @property
    def steps(self) -> int:
        return int(self.batch.shape[1])

    def state(self) -> dict[str, Any]:
        return {"batch": td_state(self.batch), "dones": self.dones.clone(), "frames_before": self.frames_before,
                "validated": self.validated, "checkpoint": self.checkpoint, "group_start": self.group_start}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> OpenBatch:
        group_start = state["group_start"]
        return cls(batch=td_from_state(state["batch"]), dones=state["dones"].clone(),
                   frames_before=int(state["frames_before"]), validated=bool(state["validated"]),
                   checkpoint=bool(state["checkpoint"]), group_start=None if group_start is None else int(group_start))


@dataclass
class Restored:
    """What :func:`restore` gives back to the trainer."""

    open_batch: OpenBatch | None
    batch_ends_left: int
    losses: list[tuple[float, float]]
    round_updates: int


def td_state(td: TensorDictBase) -> dict[str, Any]:
    """A tensordict as plain dicts of tensors (what ``torch.load(weights_only=True)`` reads back), with
    the batch size of every nested tensordict: ``{"batch_size": [...], "entries": {key: tensor | state}}``.

    Raises:
        TypeError: an entry that is neither a tensor nor a tensordict, naming it.
    """
    entries: dict[str, Any] = {}
    for key, value in td.items():
        if isinstance(value, TensorDictBase):
            entries[key] = td_state(value)
        elif isinstance(value, torch.Tensor) and not is_tensor_collection(value):
            entries[key] = value.detach().cpu().clone()
        else:
            raise TypeError(f"cannot save the tensordict entry {key!r}: a {type(value).__name__}, not a tensor.")
    return {"batch_size": list(td.batch_size), "entries": entries}


def td_from_state(state: dict[str, Any], device: Any = None) -> TensorDict:
    """The tensordict :func:`td_state` saved (nested tensordicts with their own batch sizes)."""
    entries = {k: td_from_state(v, device) if isinstance(v, dict) else v for k, v in state["entries"].items()}
    return TensorDict(entries, batch_size=list(state["batch_size"]), device=device)


def env_view(learner: Any) -> Any:
    """The env view that owns the learner's running episodes and their generators: the batched TorchRL
    env, or the Python env (PettingZoo / Gymnasium) under TorchRL's wrapper."""
    base = learner.env.base_env
    if hasattr(base, "episode_state"):
        return base
    env = base._env  # TorchRL's PettingZooWrapper / GymWrapper hold the Python env here
    return getattr(env, "unwrapped", env)


def _to_torch(obj: Any) -> Any:
    """numpy arrays as tensors (a checkpoint is read with ``weights_only=True``), through dicts and lists."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(obj.copy())
    if isinstance(obj, dict):
        return {k: _to_torch(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_torch(v) for v in obj]
    return obj


def _to_numpy(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.numpy().copy()
    if isinstance(obj, dict):
        return {k: _to_numpy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_numpy(v) for v in obj]
    return obj


def capture(learner: Any, collector: Any, ends: EpisodeEnds, *, batch_ends_left: int,
            losses: list[tuple[float, float]], round_updates: int, open_batch: OpenBatch | None = None
            ) -> dict[str, Any]:
    """The ``resume_state`` of a checkpoint (see the module docstring): copies, so that a later step
    of the run does not change it."""
    carrier = collector._carrier  # the collector's own name for the tensordict the next step starts from
    pool = collector.state_dict().get("traj_pool") if collector.track_traj_ids else None
    return {
        "env": _to_torch(env_view(learner).episode_state()),
        "collector": {"carrier": td_state(carrier), "traj_pool": pool},
        "episode_ends": ends.state_dict(),
        "batch_ends_left": int(batch_ends_left),
        "losses": [[float(a), float(c)] for a, c in losses],
        "round_updates": int(round_updates),
        "open_batch": None if open_batch is None else open_batch.state(),
    }


def check(state: dict[str, Any], learner: Any, n_envs: int) -> None:
    """Read every part of a checkpoint's ``resume_state`` against the learner's env before a resume
    writes anything (the env takes the saved episodes; building the collector resets it again, and
    :func:`restore` puts them back after).

    Raises:
        ValueError: a part is missing, damaged or of another env, naming it.
    """
    try:
        env_view(learner).load_episode_state(_to_numpy(state["env"]))
        td_from_state(state["collector"]["carrier"])
        EpisodeEnds(n_envs).load_state_dict(state["episode_ends"])
        if state["open_batch"] is not None:
            ob = OpenBatch.from_state(state["open_batch"])
            if tuple(ob.dones.shape) != (n_envs, ob.steps):
                raise ValueError(f"open_batch: done flags of shape {tuple(ob.dones.shape)} for a batch of "
                                 f"{tuple(ob.batch.shape)}")
        left = int(state["batch_ends_left"])
        if left < 0 or (state["open_batch"] is None and left != 0):
            raise ValueError(f"batch_ends_left: {left} episode ends left open")
        for actor_loss, critic_loss in state["losses"]:
            float(actor_loss), float(critic_loss)
        int(state["round_updates"])
    except KeyError as exc:
        raise ValueError(f"resume_state lacks the entry {exc}") from None
    except (RuntimeError, TypeError, IndexError) as exc:  # a tensordict or tensor of another shape
        detail = str(exc).splitlines()[0] if str(exc) else ""
        raise ValueError(f"resume_state: {type(exc).__name__}: {detail}") from None


def restore(state: dict[str, Any], learner: Any, collector: Any, ends: EpisodeEnds) -> Restored:
    """Put a checkpoint's ``resume_state`` back into a freshly built learner env, ``collector`` and
    ``ends`` (after the collector was built: building it resets the env).

    Raises:
        ValueError: the state does not fit this env (another number of vehicles or other options),
            naming the entry.
    """
    env_view(learner).load_episode_state(_to_numpy(state["env"]))
    saved = state["collector"]
    fresh = collector._carrier
    collector._carrier = td_from_state(saved["carrier"], device=fresh.device)
    if saved.get("traj_pool") is not None and collector.track_traj_ids:
        collector._traj_pool.load_state_dict(saved["traj_pool"])
    ends.load_state_dict(state["episode_ends"])
    ob = state.get("open_batch")
    return Restored(open_batch=None if ob is None else OpenBatch.from_state(ob),
                    batch_ends_left=int(state["batch_ends_left"]),
                    losses=[(float(a), float(c)) for a, c in state["losses"]],
                    round_updates=int(state["round_updates"]))
