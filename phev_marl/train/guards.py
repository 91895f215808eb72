"""The trainer's NaN guard: a non-finite loss, action or network parameter stops the run where it appears.

Checked after every round of updates, before any checkpoint of that round is written, so the last
checkpoint on disk stays a finite one.

Example:
    >>> check_losses([(0.1, 2.0)], "episode 1")
    >>> check_losses([(float("nan"), 2.0)], "episode 1")
    Traceback (most recent call last):
    ...
    phev_marl.train.guards.NonFiniteError: non-finite loss at episode 1: actor nan, critic 2.0; ...
"""

from __future__ import annotations

import math
from typing import Any

import torch

__all__ = ["NonFiniteError", "check_finite", "check_losses"]

_KEPT = "The last checkpoint is kept as it was."


class NonFiniteError(RuntimeError):
    """A loss, an action or a network parameter became NaN or infinite; the run stops there and the
    last checkpoint (written before it) stays as it was."""


def check_losses(losses: list[tuple[float, float]], where: str) -> None:
    """NonFiniteError if any ``(actor loss, critic loss)`` is NaN or infinite."""
    for actor_loss, critic_loss in losses:
        if not (math.isfinite(actor_loss) and math.isfinite(critic_loss)):
            raise NonFiniteError(f"non-finite loss at {where}: actor {actor_loss}, critic {critic_loss}; the "
                                 f"learning rates may be too large. {_KEPT}")


def check_finite(learner: Any, batch: Any, new_losses: list[tuple[float, float]], where: str) -> None:
    """Stop with :class:`NonFiniteError` if this round's losses, the collected actions of ``batch`` or
    (after an update) any network parameter of ``learner`` is NaN or infinite; ``where`` says when
    (episode, frame, update) for the message."""
    check_losses(new_losses, where)
    action = batch.get(learner.keys.action)
    if not bool(torch.isfinite(action).all()):
        raise NonFiniteError(f"non-finite action at {where}: the actor's output is NaN or infinite. {_KEPT}")
    if new_losses:
        for name, p in learner.loss.named_parameters():
            if not bool(torch.isfinite(p).all()):
                raise NonFiniteError(f"non-finite parameter {name} at {where} (a NaN or infinite gradient "
                                     f"reached it). {_KEPT}")
