"""Training episodes: which vehicles finished an episode in a collected batch, and what each one produced.

The batched backend runs ``env.num_envs`` vehicles, each its own episodes; a collected batch is
``[vehicles, steps]``. :class:`EpisodeEnds` finds the episodes that end in a batch, in time order and
grouped by the step they end at (the vehicles run in step, so a group is usually all of them), and
counts each episode's frames across batches. :func:`episode_record` reads one finished episode off
the batch (:class:`EpisodeRecord`, a row of ``metrics.json`` ``history``).

Example:
    >>> ends = EpisodeEnds(2)
    >>> import numpy as np
    >>> [(step, list(v)) for step, v in ends.groups(np.array([[False, True], [False, True]]))]
    [(1, [0, 1])]
    >>> ends.close(0, 1), ends.close(1, 1)
    (2, 2)
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from phev_marl.sim.metrics import fuel_l_per_100km, soc_error_pct

__all__ = ["EpisodeEnds", "EpisodeRecord", "episode_record", "episode_scalars", "mean_record"]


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


def episode_record(learner: Any, vehicle: Any, nxt: Any, *, episode: int, frames_in_episode: int,
                   losses: list[tuple[float, float]], n_updates: int, wall_s: float, frames_total: int,
                   wall_time_s: float) -> EpisodeRecord:
    """The record of the episode that ended at ``nxt`` (the batch's ``"next"`` entry of that vehicle and
    step): its rewards per agent, fuel and SoC from the env's info, and the round's mean losses."""
    keys = learner.keys
    er = nxt.get(keys.episode_reward).reshape(-1).tolist()  # one value per agent
    reward = {agent: float(er[i]) for i, agent in enumerate(learner.agents)}

    def info(name: str) -> float:
        return float(nxt.get(keys.info(name)).reshape(-1)[0])

    distance = info("distance_km")  # driven this episode (its own cycle of a mix, truncated or not)
    soc_end = info("soc")
    soc0 = info("soc_initial")
    return EpisodeRecord(
        episode=episode,
        frames=frames_total,
        steps=frames_in_episode,
        reward=reward,
        reward_total=float(sum(reward.values())),
        fuel_l_per_100km=fuel_l_per_100km(info("fuel_g"), distance, vehicle),
        fuel_corrected_l_per_100km=fuel_l_per_100km(info("fuel_corrected_g"), distance, vehicle),
        soc_end=soc_end,
        soc_error_pct=soc_error_pct(soc0, soc_end),
        loss_actor=float(np.mean([x[0] for x in losses])) if losses else None,
        loss_critic=float(np.mean([x[1] for x in losses])) if losses else None,
        updates=n_updates,
        ou_eps=learner.eps,
        frames_per_s=frames_in_episode / wall_s if wall_s > 0 else float("nan"),
        wall_time_s=wall_time_s,
    )


def mean_record(records: list[EpisodeRecord]) -> EpisodeRecord:
    """One record for a group of episodes that ended together: the mean of each number, the last
    episode's index, frame count and wall time (a single record as it is)."""
    if len(records) == 1:
        return records[0]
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


def episode_scalars(rec: EpisodeRecord, updates: int) -> dict[str, float]:
    """The TensorBoard scalars (``train/...``) of an episode's record; ``updates``: the run's so far."""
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
    s["train/updates"] = float(updates)
    return s


class EpisodeEnds:
    """The frames of each vehicle's running episode, across collected batches.

    Per batch: :meth:`groups` lists the episode ends, :meth:`close` takes one (its frame count), and
    :meth:`carry` moves the frames after each vehicle's last end into its running episode.
    """

    def __init__(self, n_envs: int) -> None:
        self._frames = np.zeros(n_envs, dtype=np.int64)  # steps of each vehicle's running episode before this batch
        self._last_end = np.full(n_envs, -1, dtype=np.int64)  # step of each vehicle's last end in this batch

    def groups(self, dones: Any, closed: int = 0) -> Iterator[tuple[int, Iterator[int]]]:
        """``(step, vehicles)`` of the episodes that end in a batch whose ``done`` flags are ``dones``
        (``[vehicles, steps]``), in time order: one group per step. ``closed > 0``: the batch's first
        ``closed`` ends were closed already (a batch continued from a checkpoint, with this object's
        state as :meth:`state_dict` saved it then); the groups start after them."""
        if closed == 0:
            self._last_end[:] = -1
        ends = sorted((int(j), int(i)) for i, j in np.argwhere(np.asarray(dones)))[closed:]  # (step, vehicle)
        for j, group in itertools.groupby(ends, key=lambda e: e[0]):
            yield j, (i for _, i in group)

    def state_dict(self) -> dict[str, list[int]]:
        """The frames of each vehicle's running episode and its last end in the batch (to continue)."""
        return {"frames": self._frames.tolist(), "last_end": self._last_end.tolist()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put back what :meth:`state_dict` returned (of as many vehicles); ValueError otherwise."""
        frames, last_end = np.asarray(state["frames"], dtype=np.int64), np.asarray(state["last_end"], dtype=np.int64)
        if frames.shape != self._frames.shape or last_end.shape != self._last_end.shape:
            raise ValueError(f"episode ends state: expected {self._frames.size} vehicles, got {frames.size}.")
        self._frames[:], self._last_end[:] = frames, last_end

    def close(self, vehicle: int, step: int) -> int:
        """End ``vehicle``'s episode at ``step`` of this batch; returns its frames."""
        frames = int(self._frames[vehicle]) + step - int(self._last_end[vehicle])
        self._last_end[vehicle] = step
        self._frames[vehicle] = 0
        return frames

    def carry(self, steps: int) -> None:
        """The batch of ``steps`` steps is done: its frames after each vehicle's last end run on."""
        self._frames += steps - 1 - self._last_end
