"""The one number validator of the project, at the lowest layer (numpy only).

Every layer checks its numbers here, under one rule and one message format, so that an error always
names the field, says what was expected and shows the value:

* not a real number (``bool``, ``str``, ``None`` ...): ``"<name> must be a number, got 'x' (str)"``;
* NaN or infinite: ``"<name> must be finite, got nan"``;
* out of bounds: ``"<name> must be >= 0.0, got -1.0"`` (``>``/``<`` for open bounds; the bound that
  is broken);
* integers: ``"<name> must be an integer >= 2, got 1"`` (``in [low, high]`` with both bounds).

A ``hint`` (how to fix it) is appended after a semicolon; ``error`` picks the exception class (a
subclass of ValueError, e.g. the training config's ``ConfigError``).

Example:
    >>> number("alpha", 2)
    2.0
    >>> number("alpha", 0.0, low=0.0, low_open=True)
    Traceback (most recent call last):
    ValueError: alpha must be > 0.0, got 0.0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["choice", "integer", "number"]


def _tail(value: Any, hint: str) -> str:
    return f", got {value!r}" + (f"; {hint}" if hint else "") + "."


def number(name: str, value: Any, *, low: float | None = None, high: float | None = None, low_open: bool = False,
           high_open: bool = False, hint: str = "", error: type[ValueError] = ValueError) -> float:
    """``value`` as a finite float inside the bounds, or ``error`` naming ``name``.

    Args:
        name: the field, as the user wrote it (``env.alpha``, ``battery.capacity_ah``).
        value: an int or float (numpy scalars too; not bool).
        low, high: bounds (None: unbounded).
        low_open, high_open: the bound itself is excluded.
        hint: how to fix it, appended to the message.
        error: the exception class.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"{name} must be a number, got {value!r} ({type(value).__name__})" + (f"; {hint}" if hint else "")
                    + ".")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{name} must be finite" + _tail(v, hint))
    if low is not None and (v <= low if low_open else v < low):
        raise error(f"{name} must be {'>' if low_open else '>='} {low}" + _tail(v, hint))
    if high is not None and (v >= high if high_open else v > high):
        raise error(f"{name} must be {'<' if high_open else '<='} {high}" + _tail(v, hint))
    return v


def integer(name: str, value: Any, *, low: int | None = None, high: int | None = None, hint: str = "",
            error: type[ValueError] = ValueError) -> int:
    """``value`` as an int inside ``[low, high]``, or ``error`` naming ``name`` (floats and bools are rejected)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        want = (f" in [{low}, {high}]" if low is not None and high is not None
                else f" >= {low}" if low is not None else f" <= {high}" if high is not None else "")
        raise error(f"{name} must be an integer{want}, got {value!r} ({type(value).__name__})"
                    + (f"; {hint}" if hint else "") + ".")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        want = (f" in [{low}, {high}]" if low is not None and high is not None
                else f" >= {low}" if low is not None else f" <= {high}")
        raise error(f"{name} must be an integer{want}" + _tail(v, hint))
    return v


def choice(name: str, value: Any, choices: Sequence[str], *, error: type[ValueError] = ValueError) -> str:
    """``value`` if it is one of ``choices``, or ``error`` listing them."""
    if value not in choices:
        raise error(f"{name} must be one of {list(choices)}, got {value!r}; e.g. {name}={choices[0]}.")
    return str(value)
