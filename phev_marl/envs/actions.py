"""The actions of the env's views, checked: one array conversion and the two commands' layouts."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from phev_marl.envs.core import BatchedCore

__all__ = ["action_array", "action_value", "joint_commands", "single_commands"]


def action_array(who: str, action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """An action as a float64 array of ``shape``, or a ValueError naming ``who``, the shape and the dtype.

    Only real numbers are accepted (bool, complex, strings and objects are rejected)."""
    if type(action) is np.ndarray and action.shape == shape and action.dtype.kind == "f":
        return action.astype(np.float64, copy=False)
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise ValueError(
            f"action for {who} must be a numeric array (real dtype) of shape {shape}, got {type(action).__name__} "
            f"{action!r} (dtype {arr.dtype}); pass e.g. np.zeros({shape}, dtype=np.float32) with values in [-1, 1]."
        )
    if arr.shape != shape:
        raise ValueError(
            f"action for {who}: expected shape {shape}, got {arr.shape}; pass e.g. "
            f"np.zeros({shape}, dtype=np.float32) with values in [-1, 1]."
        )
    return arr.astype(np.float64)


def action_value(who: str, action: Any) -> float:
    """The one value of an action of shape (1,) as a Python float, checked as :func:`action_array` checks
    it (a float array's value converts exactly as numpy's cast to float64 does; the N = 1 views write it
    into their float64 commands)."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        return action.item()
    return float(action_array(who, action, (1,))[0])


def joint_commands(core: BatchedCore, u: np.ndarray, action: Any, shape: tuple[int, ...], who: str,
                   names: Sequence[str]) -> np.ndarray:
    """The two commands of every vehicle in ``u`` (N, 2) from ``action`` (of ``shape``), checked and clipped
    (``names`` name the two columns in errors); the joint env, its vector env and the batched views."""
    u[:] = action_array(who, action, shape).reshape(u.shape)
    return core.check_actions(u, names)


def single_commands(core: BatchedCore, u: np.ndarray, action: Any, shape: tuple[int, ...], who: str,
                    u_mg2: float, name: str) -> np.ndarray:
    """``u_mg1`` of every vehicle from ``action`` (checked and clipped; ``name`` in errors) with MG2's fixed
    command ``u_mg2``, in ``u`` (N, 2): the single-agent env, its vector env and the batched view."""
    u[:, 0] = action_array(who, action, shape).reshape(-1)
    u[:, 1] = u_mg2
    u[:, :1] = core.check_actions(u[:, :1], (name,))
    return u
