"""phev-marl: multi-agent DDPG energy management for multi-mode (i-MMD class) plug-in hybrids.

Importing the package imports nothing else: each layer is imported on its own, bottom to top
(docs/architecture.md). It registers the Gymnasium ids ``phev_marl/MultiModePHEV-Single-v0`` and
``phev_marl/MultiModePHEV-Joint-v0`` without importing Gymnasium (at once if Gymnasium is loaded,
else when it is: :mod:`phev_marl._registration`), so ``import phev_marl`` is all
``gymnasium.make(id)`` and ``gymnasium.make_vec(id)`` need. The PettingZoo env is
:mod:`phev_marl.envs.multimode_phev_v0`.

:func:`set_threads` (:mod:`phev_marl.threads`, loaded on first use) sets the CPU threads of the
simulator, numpy's BLAS and torch; call it beside another RL library (docs/integrations.md, Threads).

Example:
    >>> import gymnasium, phev_marl
    >>> "phev_marl/MultiModePHEV-Joint-v0" in gymnasium.registry
    True
"""

from __future__ import annotations

from typing import Any

from phev_marl._registration import register_on_import as _register_on_import

__version__ = "0.1.0"

__all__ = ["__version__", "set_threads"]

_register_on_import()


def __getattr__(name: str) -> Any:
    # set_threads loads numba and threadpoolctl: only when it is used, so that `import phev_marl` stays bare.
    if name == "set_threads":
        from phev_marl.threads import set_threads

        return set_threads
    raise AttributeError(f"module 'phev_marl' has no attribute {name!r}")
