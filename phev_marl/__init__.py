"""phev-marl: multi-agent DDPG energy management for multi-mode (i-MMD class) plug-in hybrids.

Importing the package imports nothing else: each layer is imported on its own, bottom to top
(docs/architecture.md). It registers the Gymnasium ids ``phev_marl/MultiModePHEV-Single-v0`` and
``phev_marl/MultiModePHEV-Joint-v0`` without importing Gymnasium (at once if Gymnasium is loaded,
else when it is: :mod:`phev_marl._registration`), so ``import phev_marl`` is all
``gymnasium.make(id)`` and ``gymnasium.make_vec(id)`` need. The PettingZoo env is
:mod:`phev_marl.envs.multimode_phev_v0`.

Example:
    >>> import gymnasium, phev_marl
    >>> "phev_marl/MultiModePHEV-Joint-v0" in gymnasium.registry
    True
"""

from phev_marl._registration import register_on_import as _register_on_import

__version__ = "0.1.0"

_register_on_import()
