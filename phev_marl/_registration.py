"""The Gymnasium ids of phev-marl, registered with Gymnasium by ``import phev_marl`` without importing it.

Gymnasium 1.x loads no plugin entry points (its ``envs/registration.py`` has none since 1.0), so a
package's ids exist only once the package has run ``gymnasium.register``. This base layer must not
import Gymnasium (docs/architecture.md), and ``import phev_marl`` stays as cheap as it was, so
:func:`register_on_import` does the registering when both are loaded:

* Gymnasium already imported: the ids are registered at once;
* not yet: a finder on ``sys.meta_path`` waits for the import of ``gymnasium.envs.registration``,
  lets the normal loader run it and registers the ids right after (then leaves ``sys.meta_path``).

Either way ``gymnasium.make(id)``, ``gymnasium.make_vec(id)`` and libraries that call them (SB3's
``make_vec_env``, Tianshou's ``EnvFactoryRegistered``) find the ids in any process that has imported
``phev_marl``; a worker started with ``spawn`` or ``forkserver`` re-imports the main script, so its
``import phev_marl`` registers them there too. Entry points are strings: the env layer is imported
by ``gymnasium.make`` only.
"""

from __future__ import annotations

import sys
from importlib.abc import Loader, MetaPathFinder
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import Any, Sequence

__all__ = ["GYM_IDS", "register_ids", "register_on_import"]

GYM_IDS: dict[str, tuple[str, str]] = {
    "phev_marl/MultiModePHEV-Single-v0": ("phev_marl.envs.gym_envs:MultiModePHEVSingleEnv",
                                          "phev_marl.envs.gym_envs:MultiModePHEVSingleVectorEnv"),
    "phev_marl/MultiModePHEV-Joint-v0": ("phev_marl.envs.gym_envs:MultiModePHEVJointEnv",
                                         "phev_marl.envs.gym_envs:MultiModePHEVJointVectorEnv"),
}
"""Gymnasium id -> (entry point, vector entry point)."""

_REGISTRATION_MODULE = "gymnasium.envs.registration"


def register_ids(registration: Any) -> None:
    """Register :data:`GYM_IDS` with ``registration`` (the module ``gymnasium.envs.registration``);
    idempotent."""
    for env_id, (entry_point, vector_entry_point) in GYM_IDS.items():
        if env_id not in registration.registry:
            registration.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)


class _RegisterAfterExec(Loader):
    """The loader of ``gymnasium.envs.registration``, which registers the ids once the module has run
    and then puts the original loader back on the module."""

    def __init__(self, loader: Loader) -> None:
        self._loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        module.__loader__ = self._loader
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        register_ids(module)

    def __getattr__(self, name: str) -> Any:  # get_source, get_filename, ... of the original loader
        if name == "_loader":  # not yet set (a copy being built): no recursion
            raise AttributeError(name)
        return getattr(self._loader, name)


class _AwaitGymnasium(MetaPathFinder):
    """Finds nothing itself: hands the spec of ``gymnasium.envs.registration`` that the other finders
    give out with :class:`_RegisterAfterExec` as its loader."""

    def find_spec(self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
                  ) -> ModuleSpec | None:
        if fullname != _REGISTRATION_MODULE:
            return None
        for finder in [f for f in sys.meta_path if f is not self]:
            find = getattr(finder, "find_spec", None)
            spec = None if find is None else find(fullname, path, target)
            if spec is not None:
                break
        else:
            return None
        if spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return None  # not a loader to wrap: the normal import runs it (and the ids come with phev_marl.envs)
        sys.meta_path.remove(self)  # one import to watch; safe here: importlib stops at the spec returned
        spec.loader = _RegisterAfterExec(spec.loader)
        return spec


def register_on_import() -> None:
    """Register :data:`GYM_IDS` now if Gymnasium is imported, else as soon as it is (see the module doc)."""
    registration = sys.modules.get(_REGISTRATION_MODULE)
    if registration is not None and hasattr(registration, "register"):
        register_ids(registration)
    elif not any(isinstance(f, _AwaitGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AwaitGymnasium())
