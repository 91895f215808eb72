"""The Gymnasium ids of the env layer (the table :data:`phev_marl._registration.GYM_IDS`).

``import phev_marl`` registers them already (:mod:`phev_marl._registration`); importing this layer
registers them again, idempotently, so that ``gymnasium.make("phev_marl.envs:<id>")`` works too.
String entry points: the env classes are imported by ``gymnasium.make`` / ``gymnasium.make_vec`` only.
Each id has a native vector env: ``gymnasium.make_vec(id, num_envs=N)`` (Gymnasium's default
``vectorization_mode="vector_entry_point"`` for such ids) steps N vehicles in one kernel call.

Example:
    >>> import gymnasium, phev_marl.envs
    >>> "phev_marl/MultiModePHEV-Joint-v0" in gymnasium.registry
    True
"""

from __future__ import annotations

import gymnasium.envs.registration

from phev_marl._registration import GYM_IDS, register_ids

__all__ = ["GYM_IDS", "register_envs"]


def register_envs() -> None:
    """Register :data:`GYM_IDS` with Gymnasium (idempotent)."""
    register_ids(gymnasium.envs.registration)
