"""``multimode_phev_v0``: the versioned entry points of :class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv`.

* ``parallel_env(**kwargs)``: the PettingZoo ParallelEnv (native form; use this one for training);
* ``raw_env(**kwargs)``: the AEC form, ``parallel_to_aec_wrapper`` over the ParallelEnv, unwrapped;
* ``env(**kwargs)``: the AEC form with the standard wrapper (``OrderEnforcingWrapper``, what
  ``pettingzoo.utils.parallel_to_aec`` applies), made strict: ``step`` after the episode ended raises
  ``ValueError`` (PettingZoo's wrapper only logs a warning and ignores the call). ``ClipOutOfBoundsWrapper`` is deliberately not used:
  the env clips out-of-range actions itself and counts them in ``info["action_clipped"]``.

Arguments are those of :class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv`: ``options`` (an
:class:`~phev_marl.envs.options.EnvOptions`) or ``preset=``, ``vehicle=``, ``soc_window=``, ``render_mode=`` and
single options as keyword overrides.

Example:
    >>> from phev_marl.envs import multimode_phev_v0
    >>> aec = multimode_phev_v0.env(cycle="udds")
    >>> aec.reset(seed=0)
    >>> aec.agent_selection
    'mg1'
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.env import AECEnv
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from phev_marl.envs.multimode_phev import MultiModePHEVEnv
from phev_marl.envs.options import EnvOptions

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(options: EnvOptions | None = None, **kwargs: Any) -> MultiModePHEVEnv:
    """The ParallelEnv ``multimode_phev_v0``: ``parallel_env()`` is the default env (the one ``phev-marl
    train`` trains), ``parallel_env(preset="paper", relevance_ratio=0.4)`` a preset with an override."""
    return MultiModePHEVEnv(options, **kwargs)


def raw_env(options: EnvOptions | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form without wrappers."""
    return parallel_to_aec_wrapper(MultiModePHEVEnv(options, **kwargs))


class _StrictOrderEnforcingWrapper(OrderEnforcingWrapper):
    """PettingZoo's ``OrderEnforcingWrapper`` that raises on a step after the episode ended (the
    ParallelEnv raises there too) instead of warning and ignoring it."""

    def step(self, action: Any) -> None:
        if self._has_reset and not self.agents:
            raise ValueError("step() called after the episode ended (every agent is truncated or terminated); "
                             "call reset() first.")
        super().step(action)


def env(options: EnvOptions | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form with PettingZoo's standard ``OrderEnforcingWrapper`` (strict at the episode end)."""
    return _StrictOrderEnforcingWrapper(parallel_to_aec_wrapper(MultiModePHEVEnv(options, **kwargs)))
