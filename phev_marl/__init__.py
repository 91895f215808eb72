"""phev-marl: multi-agent DDPG energy management for multi-mode (i-MMD class) plug-in hybrids.

Importing the package imports nothing else: each layer is imported on its own, bottom to top
(docs/architecture.md). The Gymnasium ids ``phev_marl/MultiModePHEV-Single-v0`` and
``phev_marl/MultiModePHEV-Joint-v0`` are registered by the env layer, :mod:`phev_marl.envs` (import it,
or let Gymnasium do it: ``gymnasium.make("phev_marl.envs:phev_marl/MultiModePHEV-Single-v0")``). The
PettingZoo env is :mod:`phev_marl.envs.multimode_phev_v0`.
"""

__version__ = "0.1.0"
