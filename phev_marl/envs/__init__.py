"""Environments over the shared simulator: the PettingZoo ``multimode_phev_v0`` and two Gymnasium envs.

* :mod:`phev_marl.envs.multimode_phev_v0`: ``parallel_env``, ``env`` (AEC), ``raw_env``;
* :class:`~phev_marl.envs.gym_envs.MultiModePHEVSingleEnv` (``phev_marl/MultiModePHEV-Single-v0``) and
  :class:`~phev_marl.envs.gym_envs.MultiModePHEVJointEnv` (``phev_marl/MultiModePHEV-Joint-v0``).

The Gymnasium ids are registered by ``import phev_marl`` (:mod:`phev_marl._registration`); importing
this package registers them too (idempotent). Its names are imported on first use (PEP 562), each
with its own module only: ``from phev_marl.envs import EnvOptions`` needs numpy alone.
Rendering (``render_mode="rgb_array"`` / ``"human"`` / ``"ansi"``) is :mod:`phev_marl.envs.render`.
Optional adapters, imported only when used: :mod:`phev_marl.envs.sb3` (SB3 through SuperSuit) and
:mod:`phev_marl.envs.benchmarl` (a BenchMARL task); docs/integrations.md.

The env card is docs/env.md. This layer imports numpy, numba (through the simulator), gymnasium and
pettingzoo, never torch; ``options.py``, ``rules.py`` and ``observation.py`` import numpy only.

Example:
    >>> from phev_marl.envs import multimode_phev_v0
    >>> multimode_phev_v0.parallel_env().possible_agents
    ['mg1', 'mg2']
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from phev_marl._registration import register_on_import

__all__ = [
    "GYM_IDS", "INFO_KEYS", "OBSERVATION_FEATURES", "PRESETS", "BatchedCore", "DrivingRules", "EnvOptions", "MultiModePHEVEnv", "MultiModePHEVJointEnv",
    "MultiModePHEVSingleEnv", "ObservationLayout", "make_torchrl_env", "multimode_phev_v0", "rewards",
    "register_envs", "vehicle_seeds",
]

# Each name's module, imported on first use (PEP 562): ``from phev_marl.envs import EnvOptions`` loads
# options.py alone (numpy), not the core (numba) nor the views (gymnasium, pettingzoo), so that an
# exported policy runs with numpy only (docs/deployment.md).
_LAZY: dict[str, tuple[str, str | None]] = {
    "INFO_KEYS": ("phev_marl.envs.core", "INFO_KEYS"),
    "BatchedCore": ("phev_marl.envs.core", "BatchedCore"),
    "vehicle_seeds": ("phev_marl.envs.core", "vehicle_seeds"),
    "PRESETS": ("phev_marl.envs.options", "PRESETS"),
    "EnvOptions": ("phev_marl.envs.options", "EnvOptions"),
    "DrivingRules": ("phev_marl.envs.rules", "DrivingRules"),
    "MultiModePHEVJointEnv": ("phev_marl.envs.gym_envs", "MultiModePHEVJointEnv"),
    "MultiModePHEVSingleEnv": ("phev_marl.envs.gym_envs", "MultiModePHEVSingleEnv"),
    "MultiModePHEVEnv": ("phev_marl.envs.multimode_phev", "MultiModePHEVEnv"),
    "OBSERVATION_FEATURES": ("phev_marl.envs.observation", "OBSERVATION_FEATURES"),
    "ObservationLayout": ("phev_marl.envs.observation", "ObservationLayout"),
    "GYM_IDS": ("phev_marl.envs.registration", "GYM_IDS"),
    "register_envs": ("phev_marl.envs.registration", "register_envs"),
    "multimode_phev_v0": ("phev_marl.envs.multimode_phev_v0", None),
    "rewards": ("phev_marl.envs.rewards", None),
}
"""Public name -> (module, attribute; None: the module itself)."""

if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from phev_marl.envs import multimode_phev_v0, rewards
    from phev_marl.envs.core import INFO_KEYS, BatchedCore, vehicle_seeds
    from phev_marl.envs.gym_envs import MultiModePHEVJointEnv, MultiModePHEVSingleEnv
    from phev_marl.envs.multimode_phev import MultiModePHEVEnv
    from phev_marl.envs.observation import OBSERVATION_FEATURES, ObservationLayout
    from phev_marl.envs.options import PRESETS, EnvOptions
    from phev_marl.envs.registration import GYM_IDS, register_envs
    from phev_marl.envs.rules import DrivingRules


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'phev_marl.envs' has no attribute {name!r}")
    module_name, attr = _LAZY[name]
    module = import_module(module_name)
    value = module if attr is None else getattr(module, attr)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


# ``phev_marl.envs:<id>`` (Gymnasium imports this package, then looks the id up): the ids are registered
# now if Gymnasium is loaded, else when it is (idempotent; ``import phev_marl`` did the same).
register_on_import()


def make_torchrl_env(system: str = "multi", num_envs: int = 1, **env_kwargs: Any) -> Any:
    """The native batched TorchRL env of ``system`` (``"multi"``, ``"single"`` or ``"joint"``) over
    ``num_envs`` vehicles: one kernel call steps them all. ``env_kwargs`` are those of
    ``multimode_phev_v0.parallel_env`` (``options`` or ``preset``, ``vehicle``, ``soc_window`` and
    single options; the two-agent rewards' options only for ``multi``; ``u_mg2_constant`` only for
    ``single``) plus ``seed``, ``device`` and ``info_keys``; with none of them, the default env, the
    one ``phev-marl train`` trains. See :class:`phev_marl.envs.torchrl_env.PHEVTorchRLEnv`.

    Example:
        >>> from phev_marl.envs import make_torchrl_env
        >>> env = make_torchrl_env("multi", num_envs=4, cycle="udds", seed=0)  # doctest: +SKIP
        >>> env.reset()["agents", "observation"].shape  # doctest: +SKIP
        torch.Size([4, 2, 5])
    """
    # Imported here on purpose: torch and torchrl are optional (the `train` extra), and this layer
    # must stay importable without them.
    from phev_marl.envs.torchrl_env import PHEVTorchRLEnv

    return PHEVTorchRLEnv(system=system, num_envs=num_envs, **env_kwargs)
