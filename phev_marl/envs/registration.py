"""The Gymnasium ids of the env layer, registered when :mod:`phev_marl.envs` is imported.

String entry points: the env classes are imported by ``gymnasium.make`` / ``gymnasium.make_vec`` only.
Each id has a native vector env: ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``
steps N vehicles in one kernel call. (Gymnasium 1.x has no plugin entry points, so registration happens
on import of the env layer; ``gymnasium.make("phev_marl.envs:<id>")`` imports it first.)

Example:
    >>> import gymnasium, phev_marl.envs
    >>> "phev_marl/MultiModePHEV-Joint-v0" in gymnasium.registry
    True
"""

from __future__ import annotations

import gymnasium

__all__ = ["GYM_IDS", "register_envs"]

GYM_IDS: dict[str, tuple[str, str]] = {
    "phev_marl/MultiModePHEV-Single-v0": ("phev_marl.envs.gym_envs:MultiModePHEVSingleEnv",
                                          "phev_marl.envs.gym_envs:MultiModePHEVSingleVectorEnv"),
    "phev_marl/MultiModePHEV-Joint-v0": ("phev_marl.envs.gym_envs:MultiModePHEVJointEnv",
                                         "phev_marl.envs.gym_envs:MultiModePHEVJointVectorEnv"),
}
"""Gymnasium id -> (entry point, vector entry point)."""


def register_envs() -> None:
    """Register :data:`GYM_IDS` with Gymnasium (idempotent)."""
    for env_id, (entry_point, vector_entry_point) in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)
