"""Hooks into the training loop: subclass :class:`Callback`, override the hooks you need and pass it to
:class:`~phev_marl.train.trainer.Trainer` (``callbacks=[...]``).

The loop calls, in this order: :meth:`~Callback.on_train_start` once the collector is built (the
untrained policy already evaluated and validated); per collected batch
:meth:`~Callback.on_batch_collected` (the batch is in the replay buffer), :meth:`~Callback.on_train_step`
after each round of gradient updates, :meth:`~Callback.on_evaluation_end` /
:meth:`~Callback.on_validation_end` after each evaluation on the test cycles and each validation, and
:meth:`~Callback.on_episodes_end` once the episodes that ended at one step are logged,
``metrics.json`` is written and the checkpoint (when due); :meth:`~Callback.on_train_end` when the loop
stops, finished or not. A callback reads the trainer (``self.trainer``: ``episode``, ``frames``,
``learner``, ``best`` ...); changing it changes the run. The progress bar is one (:class:`ProgressBar`).

Example:
    >>> class PrintKept(Callback):
    ...     def on_validation_end(self, step, cases, kept):
    ...         if kept:
    ...             print("kept the policy of episode", step)
    >>> Trainer(cfg, "/tmp/run", callbacks=[PrintKept()]).train()  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

if TYPE_CHECKING:  # for the annotations only: the trainer imports this module
    from phev_marl.train.episodes import EpisodeRecord
    from phev_marl.train.trainer import Trainer

__all__ = ["Callback", "Callbacks", "ProgressBar"]


class Callback:
    """A training-loop hook; every hook does nothing unless overridden.

    Attributes:
        trainer: the :class:`~phev_marl.train.trainer.Trainer` that runs it (set by the trainer).
    """

    trainer: Trainer

    def on_train_start(self) -> None:
        """The loop is about to collect its first batch (also of a resumed run)."""

    def on_batch_collected(self, batch: Any) -> None:
        """A batch (``[vehicles, steps]`` TensorDict) was collected and added to the replay buffer."""

    def on_train_step(self, losses: list[tuple[float, float]]) -> None:
        """A round of gradient updates ran: ``(actor loss, critic loss)`` of each update, in order."""

    def on_evaluation_end(self, tag: str, results: dict[str, dict[str, float]]) -> None:
        """The deterministic policy drove the test cycles: ``tag`` (``eval``, ``eval_last``) and
        cycle -> summary metrics."""

    def on_validation_end(self, step: int, cases: dict[str, dict[str, float]], kept: bool) -> None:
        """The policy at episode ``step`` was validated (case -> summary); ``kept``: it is now the kept one."""

    def on_episodes_end(self, records: list[EpisodeRecord]) -> None:
        """Episodes ended at one step (one record per vehicle that finished), logged, written to
        ``metrics.json`` and checkpointed (when due)."""

    def on_train_end(self) -> None:
        """The loop stopped: finished, interrupted or failed (``trainer.episode`` says where)."""


class Callbacks(Callback):
    """Several callbacks as one: each hook calls theirs in order."""

    def __init__(self, trainer: Trainer, callbacks: Sequence[Callback]) -> None:
        self.callbacks = list(callbacks)
        for cb in self.callbacks:
            cb.trainer = trainer

    def on_train_start(self) -> None:
        for cb in self.callbacks:
            cb.on_train_start()

    def on_batch_collected(self, batch: Any) -> None:
        for cb in self.callbacks:
            cb.on_batch_collected(batch)

    def on_train_step(self, losses: list[tuple[float, float]]) -> None:
        for cb in self.callbacks:
            cb.on_train_step(losses)

    def on_evaluation_end(self, tag: str, results: dict[str, dict[str, float]]) -> None:
        for cb in self.callbacks:
            cb.on_evaluation_end(tag, results)

    def on_validation_end(self, step: int, cases: dict[str, dict[str, float]], kept: bool) -> None:
        for cb in self.callbacks:
            cb.on_validation_end(step, cases, kept)

    def on_episodes_end(self, records: list[EpisodeRecord]) -> None:
        for cb in self.callbacks:
            cb.on_episodes_end(records)

    def on_train_end(self) -> None:
        for cb in self.callbacks:
            cb.on_train_end()


class ProgressBar(Callback):
    """The tqdm bar of ``phev-marl train`` (``trainer.progress``): episodes, and the last one's reward,
    corrected fuel and end SoC."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._bar: Any = None

    def on_train_start(self) -> None:
        self._bar = tqdm(total=int(self.trainer.cfg.trainer.episodes), initial=self.trainer.episode, desc="train",
                         unit="ep", disable=not self.enabled, dynamic_ncols=True)

    def on_episodes_end(self, records: list[EpisodeRecord]) -> None:
        self._bar.update(len(records))
        rec = records[-1]
        self._bar.set_postfix(reward=f"{rec.reward_total:.0f}", fuel=f"{rec.fuel_corrected_l_per_100km:.2f}",
                              soc=f"{rec.soc_end:.3f}")

    def on_train_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
