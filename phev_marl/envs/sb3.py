"""Stable-Baselines3 on the two-agent env through SuperSuit, with what SuperSuit's SB3 chain loses kept.

``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., base_class="stable_baselines3")`` turns
``multimode_phev_v0`` into an SB3 ``VecEnv`` with one slot per agent and vehicle (parameter sharing:
one SB3 policy drives both agents; observe ``agent_id`` and ``own_prev_action`` so that it can tell
them apart, docs/env.md "Parameter sharing"). Used bare, that chain (SuperSuit 3.11) gets three
things wrong, which :func:`sb3_vec_env` fixes:

1. **Cycle ends become terminations.** SB3 bootstraps a truncated episode only if the step's info says
   ``"TimeLimit.truncated": True`` (what its own ``DummyVecEnv`` adds); SuperSuit's wrapper only ORs
   ``terminated | truncated`` into ``dones``. So SAC and TD3 would treat every end of the cycle as a
   terminal state. :class:`KeepTruncation` adds the flag at the end of every cycle.
2. **The last step's info is replaced by the reset info.** SuperSuit resets the env inside the final
   step and merges the reset info over the step's, so ``info["fuel_g"]`` at the end of a cycle reads
   0 instead of the cycle's fuel. :class:`KeepTruncation` moves each reset info under the key
   ``"reset_info"``, so the step's info survives (``"terminal_observation"``, which SuperSuit adds,
   is kept too).
3. **``seed=`` fails** (``'ConcatVecEnv' object has no attribute 'seed'``): SB3 calls ``env.seed(s)``
   when a model is built with ``seed=``. The returned ``VecEnv`` takes the seed for its next reset
   (SB3's own semantics), and SuperSuit seeds vehicle ``i`` with ``s + i``.

SuperSuit and SB3 are optional: this module imports them when :func:`sb3_vec_env` is called
(``pip install stable-baselines3 supersuit``, both in the ``dev`` extra). ``examples/sb3_supersuit.py``
is the recipe; tests/test_examples.py checks the three fixes.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.wrappers import BaseParallelWrapper

from phev_marl.envs.core import AGENTS
from phev_marl.envs.multimode_phev import MultiModePHEVEnv

__all__ = ["KeepTruncation", "sb3_vec_env"]


class KeepTruncation(BaseParallelWrapper):
    """A ParallelEnv wrapper for SuperSuit's vector conversion: each info of a step that ends the cycle
    gets ``"TimeLimit.truncated"`` (True for a truncation, False for a termination), and reset infos
    come under ``info["reset_info"]`` so that they cannot overwrite the last step's info."""

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {agent: {"reset_info": info} for agent, info in infos.items()}

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        for agent, info in infos.items():
            if terminations[agent] or truncations[agent]:
                info["TimeLimit.truncated"] = bool(truncations[agent] and not terminations[agent])
        return obs, rewards, terminations, truncations, infos


def sb3_vec_env(num_vehicles: int = 1, **env_kwargs: Any) -> Any:
    """An SB3 ``VecEnv`` over ``num_vehicles`` copies of ``multimode_phev_v0.parallel_env(**env_kwargs)``:
    ``2 * num_vehicles`` slots (vehicle-major: mg1, mg2 of vehicle 0, then vehicle 1, ...), truncation
    and the last step's info kept, and ``seed()`` working (module docstring).

    Example:
        >>> from stable_baselines3 import SAC  # doctest: +SKIP
        >>> venv = sb3_vec_env(2, cycle="udds", observation=["t_dem", "soc", "agent_id", "own_prev_action"])  # doctest: +SKIP
        >>> SAC("MlpPolicy", venv, seed=0).learn(1000)  # doctest: +SKIP
    """
    try:
        import supersuit as ss
        from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper
    except ImportError:
        raise ImportError("sb3_vec_env needs SuperSuit and Stable-Baselines3: pip install supersuit "
                          "stable-baselines3 (both in phev-marl[dev]).") from None
    if isinstance(num_vehicles, bool) or not isinstance(num_vehicles, int) or num_vehicles < 1:
        raise ValueError(f"num_vehicles must be an integer >= 1, got {num_vehicles!r}.")

    class _SeededSB3VecEnv(SB3VecEnvWrapper):
        """SuperSuit's SB3 wrapper with SB3's ``seed()``: the seed is used by the next ``reset()``."""

        _next_seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            """The seed of each slot's vehicle (``seed + i`` for vehicle ``i``, both agents), used at the next reset."""
            self._next_seed = seed
            return [None if seed is None else seed + i // len(AGENTS) for i in range(self.num_envs)]

        def reset(self, seed: int | None = None, options: dict | None = None):
            seed = self._next_seed if seed is None else seed
            self._next_seed = None
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
            return observations

    vec = ss.pettingzoo_env_to_vec_env_v1(KeepTruncation(MultiModePHEVEnv(**env_kwargs)))
    vec = ss.concat_vec_envs_v1(vec, num_vehicles, num_cpus=0, base_class="gymnasium")
    return _SeededSB3VecEnv(vec)
