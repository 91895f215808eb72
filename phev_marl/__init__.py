"""phev-marl: multi-agent DDPG energy management for multi-mode (i-MMD class) plug-in hybrids.

Importing the package registers the Gymnasium ids ``phev_marl/MultiModePHEV-Single-v0`` and
``phev_marl/MultiModePHEV-Joint-v0`` (string entry points: the env modules are imported only by
``gymnasium.make`` / ``gymnasium.make_vec``; torch never). Each id has a native vector env:
``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` steps N vehicles in
one kernel call. The PettingZoo env is :mod:`phev_marl.envs.multimode_phev_v0`.
"""

__version__ = "0.1.0"

_GYM_IDS = {
    "phev_marl/MultiModePHEV-Single-v0": ("phev_marl.envs.gym_envs:MultiModePHEVSingleEnv",
                                          "phev_marl.envs.gym_envs:MultiModePHEVSingleVectorEnv"),
    "phev_marl/MultiModePHEV-Joint-v0": ("phev_marl.envs.gym_envs:MultiModePHEVJointEnv",
                                         "phev_marl.envs.gym_envs:MultiModePHEVJointVectorEnv"),
}


def _register_gym_ids() -> None:
    try:
        import gymnasium
    except ImportError:  # a core dependency; absent only where a test blocks it to prove phev_marl.sim is numpy-only
        return
    for env_id, (entry_point, vector_entry_point) in _GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)


_register_gym_ids()
