"""Environments over the shared simulator: the PettingZoo ``multimode_phev_v0`` and two Gymnasium envs.

* :mod:`phev_marl.envs.multimode_phev_v0`: ``parallel_env``, ``env`` (AEC), ``raw_env``;
* :class:`~phev_marl.envs.gym_envs.MultiModePHEVSingleEnv` (``phev_marl/MultiModePHEV-Single-v0``) and
  :class:`~phev_marl.envs.gym_envs.MultiModePHEVJointEnv` (``phev_marl/MultiModePHEV-Joint-v0``).

The env card is docs/env.md. This layer imports numpy, gymnasium and pettingzoo, never torch.

Example:
    >>> from phev_marl.envs import multimode_phev_v0
    >>> multimode_phev_v0.parallel_env().possible_agents
    ['mg1', 'mg2']
"""

from phev_marl.envs import multimode_phev_v0, rewards
from phev_marl.envs.gym_envs import MultiModePHEVJointEnv, MultiModePHEVSingleEnv
from phev_marl.envs.multimode_phev import INFO_KEYS, OBSERVATION_FEATURES, MultiModePHEVEnv, PHEVCore

__all__ = [
    "INFO_KEYS", "OBSERVATION_FEATURES", "MultiModePHEVEnv", "MultiModePHEVJointEnv", "MultiModePHEVSingleEnv",
    "PHEVCore", "multimode_phev_v0", "rewards",
]
