"""The cycle mix of an env: which cycles its episodes draw, and the learning cycle's phase orders.

Each entry of an env's ``cycle`` option is one fixed cycle, or the learning cycle with its four
phases reshuffled at every reset (each of the 24 phase orders is one *variant* of the core's tables).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

from phev_marl import cycles as _cycles

__all__ = ["LEARNING_ORDERS", "ORDER_INDEX", "cycle_mix"]

LEARNING_ORDERS: tuple[tuple[int, ...], ...] = tuple(itertools.permutations(range(len(_cycles.LEARNING_PHASES))))
"""Every phase order of the learning cycle; a vehicle's cycle variant is its order's index here."""
ORDER_INDEX: dict[tuple[int, ...], int] = {o: i for i, o in enumerate(LEARNING_ORDERS)}


def cycle_mix(cycle: Any) -> list[_cycles.DriveCycle | None]:
    """The entries of an env's ``cycle`` argument: one cycle, or a mix of them (each episode draws one).

    ``cycle`` is ``"learning"`` (the learning cycle, its phases reshuffled at every reset: ``None``
    here), any other name or CSV path :func:`phev_marl.cycles.load` takes, a
    :class:`~phev_marl.cycles.DriveCycle`, or a non-empty list of those (an entry named twice is
    drawn twice as often). ValueError naming the entry otherwise.

    Example:
        >>> [None if e is None else e.name for e in cycle_mix(["learning", "us06"])]
        [None, 'us06']
    """
    many = isinstance(cycle, Sequence) and not isinstance(cycle, str)
    items = list(cycle) if many else [cycle]
    if not items:
        raise ValueError("cycle is an empty list; give a cycle name such as 'learning', or a list of them "
                         "such as ['learning', 'us06'].")
    entries: list[_cycles.DriveCycle | None] = []
    for n, item in enumerate(items):
        if isinstance(item, str) and item.strip().lower() == "learning":
            entries.append(None)
            continue
        try:
            entries.append(_cycles.load(item))  # ValueError for an unknown name, a bad file or a wrong type
        except (ValueError, OSError) as exc:
            raise ValueError(f"cycle[{n}]: {exc}" if many else str(exc)) from None
    return entries
