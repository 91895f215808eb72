"""Gymnasium envs over the same core as ``multimode_phev_v0``: the single-agent baseline and a joint actor.

* ``phev_marl/MultiModePHEV-Single-v0`` (:class:`MultiModePHEVSingleEnv`): the paper's single-agent
  baseline (eq. 19, 22-23). The action is ``u_mg1``; MG2 follows a fixed rule.
* ``phev_marl/MultiModePHEV-Joint-v0`` (:class:`MultiModePHEVJointEnv`): one actor outputs both
  commands ``[u_mg1, u_mg2]``, with the global reward plus the SoC term. The paper never tried this
  MIMO-by-one-actor case; it separates the effect of splitting into two agents from the effect of
  controlling MG2 at all.

Observations, starting state, episode end and info are those of
:class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv` (see its docstring and docs/env.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from phev_marl._validate import number as finite_number
from phev_marl.envs.actions import action_array, action_value, joint_commands, single_commands
from phev_marl.envs.core import BatchedCore, load_generator_states
from phev_marl.envs.options import MULTI_ONLY_OPTIONS, EnvOptions
from phev_marl.envs.observation import check_one_actor
from phev_marl.envs.render import RENDER_FPS, RENDER_MODES, Rendering
from phev_marl.sim.params import Vehicle

__all__ = ["MultiModePHEVJointEnv", "MultiModePHEVJointVectorEnv", "MultiModePHEVSingleEnv",
           "MultiModePHEVSingleVectorEnv"]


_ACTION_NAMES: tuple[str, str] = ("u_mg1 (action[0])", "u_mg2 (action[1])")


def _one_actor_kwargs(kind: str, env_kwargs: dict[str, Any], extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """The one-actor envs take the env's options (validated by the core) but not the two-agent
    rewards' own (:data:`~phev_marl.envs.options.MULTI_ONLY_OPTIONS`): an override of one is rejected
    here, naming it (an ``options`` object that holds them is fine: this env does not read them)."""
    for name in (*MULTI_ONLY_OPTIONS, *extra):
        if name in env_kwargs:
            raise ValueError(f"{name} is not an option of the {kind} env (it has one actor; see "
                             f"MultiModePHEV{kind.split()[0]}Env); drop it.")
    return env_kwargs


class _GymBase(gymnasium.Env):
    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(self, render_mode: str | None, core_kwargs: dict[str, Any], n_actions: int) -> None:
        self.core = BatchedCore(1, **core_kwargs)
        self.options = self.core.options
        """The env's options (:class:`~phev_marl.envs.options.EnvOptions`)."""
        self._rendering = Rendering(self.core, render_mode)  # ValueError naming the modes
        self.render_mode = render_mode
        self.observation_space = gymnasium.spaces.Box(-1.0, 1.0, (self.core.obs_size,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (n_actions,), np.float32)
        self._u = self.core._u  # the core's own commands: its compiled step's fast call

    @property
    def cycle(self) -> Any:
        """The cycle driven this episode (a :class:`~phev_marl.cycles.DriveCycle`; None before reset)."""
        return self.core.cycle_of(0)

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict[str, float]]:
        """Start an episode. ``seed`` reseeds ``np_random``; ``options`` is accepted and unused."""
        super().reset(seed=seed)
        self.core.reset([0], [self.np_random])
        self._rendering.update()
        return self.core.observe()[0], self.core.info(0)

    def _drive(self, u: np.ndarray, names: tuple[str, ...]) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        """Drive one step with ``u`` (1, 2), whose first ``len(names)`` columns are the actions as given."""
        core = self.core
        core.drive(u, names, len(names))  # checks, clips and counts the actions
        self._rendering.update()
        obs, info, rewards, failed, truncated = core.last_step(0)
        return obs, rewards[2], failed, truncated, info

    def episode_state(self) -> dict[str, Any]:
        """The running episode, to continue it later in another env of the same options
        (:meth:`load_episode_state`): the core's state (:meth:`BatchedCore.state_dict
        <phev_marl.envs.core.BatchedCore.state_dict>`) and the generator's state."""
        return {"core": self.core.state_dict(), "rngs": [self.np_random.bit_generator.state]}

    def load_episode_state(self, state: dict[str, Any]) -> None:
        """Continue the episode :meth:`episode_state` returned (the next ``step`` and ``reset`` are
        those the saved env would have made). ValueError for a state of another env, naming the entry."""
        load_generator_states([self.np_random], state["rngs"])
        self.core.load_state_dict(state["core"])

    def _check_running(self) -> None:
        core = self.core
        if core.running(0):
            return
        if not core.started[0]:
            raise ValueError("step() called before reset(); call reset() first.")
        if core.failed[0] or core.k[0] >= core.episode_steps[0]:  # core.done[0], without its arrays
            raise ValueError("step() called after the episode ended (truncated at the end of the cycle); call reset().")

    def render(self) -> str | np.ndarray | None:
        """``"ansi"``: one status line; ``"rgb_array"``: the frame (:mod:`phev_marl.envs.render`), (400, 640, 3)
        uint8; ``"human"``: the frame in a window (shown at every step; a warning where no display exists)."""
        return self._rendering.render()

    def close(self) -> None:
        self._rendering.close()


class MultiModePHEVSingleEnv(_GymBase):
    """The paper's single-agent baseline: one DDPG actor commands ``u_mg1``; MG2 follows a fixed rule.

    **Action**: ``Box(-1, 1, (1,), float32)``, ``u_mg1`` (as agent ``mg1`` of ``multimode_phev_v0``).

    **MG2 rule**: the paper keeps "u_mot2 constant"; this is read as ``u_mg2 = u_mg2_constant = 1``:
    MG2 is always asked for its full available torque, which the simulator caps at the demand, so MG2
    covers the demand whenever it can and the engine joins in parallel only when MG2 saturates and the
    clutch can close; braking demand is regenerated by MG2 up to its limit.

    **Reward** (eq. 22-23, kW): ``r = -alpha * P_loss_kW - beta * |soc_ref - soc|``, ``beta = 0`` if
    ``soc >= soc_ref`` else ``beta_low``; ``info["r_local"]`` is the SoC term.

    Args:
        u_mg2_constant: the fixed MG2 command in [-1, 1], default 1.0.
        options, preset, vehicle, soc_window, render_mode, **overrides: as
            :class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv`; the two-agent rewards' options
            (``relevance_ratio``, ``mg1_start_cost``, ``mg2_soc_term``) are not read and not accepted as overrides.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import phev_marl.envs  # registers the ids
        >>> env = gym.make("phev_marl/MultiModePHEV-Single-v0", cycle="udds")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.array([0.2], np.float32))
        >>> obs.shape, terminated, truncated
        ((5,), False, False)
    """

    def __init__(self, options: EnvOptions | None = None, *, preset: str | None = None,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 u_mg2_constant: float = 1.0, render_mode: str | None = None, **overrides: Any) -> None:
        self.u_mg2_constant = finite_number("u_mg2_constant", u_mg2_constant, low=-1.0, high=1.0)
        super().__init__(render_mode, dict(options=options, preset=preset, vehicle=vehicle, soc_window=soc_window,
                                           **_one_actor_kwargs("Single", overrides)), 1)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        """Drive one 1 s step with ``u_mg1 = action[0]`` and ``u_mg2 = u_mg2_constant``."""
        self._check_running()
        u = self._u
        u[0, 0] = action_value(_ACTION_NAMES[0], action)
        u[0, 1] = self.u_mg2_constant
        return self._drive(u, _ACTION_NAMES[:1])


class MultiModePHEVJointEnv(_GymBase):
    """One actor for both machines: the action is ``[u_mg1, u_mg2]``.

    **Action**: ``Box(-1, 1, (2,), float32)``: index 0 ``u_mg1``, index 1 ``u_mg2`` (meanings as the
    agents ``mg1`` and ``mg2`` of ``multimode_phev_v0``).

    **Reward** (kW): the global reward plus the SoC term, ``r = -alpha * P_loss_kW - beta * |soc_ref -
    soc|`` (the same sum as eq. 22: with one actor there is nothing to split into local terms);
    ``info["r_local"]`` is the SoC term.

    Args:
        options, preset, vehicle, soc_window, render_mode, **overrides: as
            :class:`~phev_marl.envs.multimode_phev.MultiModePHEVEnv`; the two-agent rewards' options
            (``relevance_ratio``, ``mg1_start_cost``, ``mg2_soc_term``) are not read and not accepted as overrides.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import phev_marl.envs  # registers the ids
        >>> env = gym.make("phev_marl/MultiModePHEV-Joint-v0", cycle="udds")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], np.float32))
        >>> sorted(info)[:3]
        ['action_clipped', 'battery_power_kw', 'eng_speed_rpm']
    """

    def __init__(self, options: EnvOptions | None = None, *, preset: str | None = None,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        super().__init__(render_mode, dict(options=options, preset=preset, vehicle=vehicle, soc_window=soc_window,
                                           **_one_actor_kwargs("Joint", overrides)), 2)
        check_one_actor(self.core.observation, "joint env")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        """Drive one 1 s step with ``u_mg1, u_mg2 = action``."""
        self._check_running()
        self._u[0] = action_array("the joint action [u_mg1, u_mg2]", action, (2,))
        return self._drive(self._u, _ACTION_NAMES)


def _autoreset_mode(value: Any) -> AutoresetMode:
    """``autoreset_mode`` as an :class:`~gymnasium.vector.AutoresetMode` (the enum or its value)."""
    try:
        mode = AutoresetMode(value)
    except ValueError:
        mode = None
    if mode not in _AUTORESET_MODES:
        raise ValueError(f"autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP (or "
                         f"{AutoresetMode.NEXT_STEP.value!r} / {AutoresetMode.SAME_STEP.value!r}), got {value!r}.")
    return mode


_AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


class _VectorBase(VectorEnv):
    """N vehicles of one :class:`~phev_marl.envs.core.BatchedCore`, stepped by one kernel call.

    Gymnasium's vector API in either autoreset mode (``autoreset_mode=``, declared in
    ``metadata["autoreset_mode"]``), each with exactly the episodes of ``SyncVectorEnv(...,
    autoreset_mode=mode)`` over the single envs:

    * ``AutoresetMode.NEXT_STEP`` (the default, Gymnasium's): the step that ends a vehicle's episode
      returns its last observation and info; the vehicle's next ``step`` resets it (its action is
      not used) and returns the new episode's first observation and reset info, reward 0 and neither
      terminated nor truncated. Gymnasium's vector wrappers (``NormalizeObservation``,
      ``FlattenObservation``, ...) need this mode.
    * ``AutoresetMode.SAME_STEP`` (TorchRL's ``GymWrapper`` needs it): a vehicle whose episode ends is
      reset inside the same ``step``; the returned observation and info are those of the new episode,
      and ``info["final_obs"]`` / ``info["final_info"]`` (with their ``_``-masks) hold the last ones.

    ``reset(seed=s)`` seeds vehicle ``i`` with ``s + i`` (Gymnasium's convention);
    ``options={"reset_mask": mask}`` resets only the marked vehicles.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    _N_ACTIONS = 2

    def __init__(self, num_envs: int, core_kwargs: dict[str, Any],
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        mode = _autoreset_mode(autoreset_mode)
        self.core = BatchedCore(num_envs, **core_kwargs)
        self.num_envs = self.core.n
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.single_observation_space = gymnasium.spaces.Box(-1.0, 1.0, (self.core.obs_size,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (self._N_ACTIONS,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._rngs: list[np.random.Generator] = []
        self._u = np.zeros((self.num_envs, 2))
        self._autoreset_envs = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: ended, reset by the next step

    @property
    def autoreset_mode(self) -> AutoresetMode:
        """How a vehicle whose episode ended is reset (``metadata["autoreset_mode"]``)."""
        return self.metadata["autoreset_mode"]

    def _infos(self, idx: np.ndarray | None = None) -> dict[str, Any]:
        arrays = self.core.info_arrays()
        out: dict[str, Any] = {}
        mask = np.ones(self.num_envs, dtype=bool) if idx is None else np.zeros(self.num_envs, dtype=bool)
        if idx is not None:
            mask[idx] = True
        for key, value in arrays.items():
            if idx is not None:
                value = np.where(mask, value, 0.0)
            out[key] = value
            out[f"_{key}"] = mask.copy()
        return out

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start every vehicle's episode (or those of ``options["reset_mask"]``)."""
        n = self.num_envs
        if seed is not None or not self._rngs:
            seeds = [seed + i for i in range(n)] if isinstance(seed, int) else (seed or [None] * n)
            if len(seeds) != n:
                raise ValueError(f"seed as a list must have num_envs={n} entries, got {len(seeds)}.")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},), got {mask!r}.")
            idx = np.flatnonzero(mask)
        else:
            idx = np.arange(n)
        self.core.reset(idx, [self._rngs[i] for i in idx.tolist()])
        self._autoreset_envs[idx] = False
        return self.core.observe(), self._infos()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Drive one step of every vehicle; those whose episode ended are reset (see the class doc)."""
        core = self.core
        if not core.started.all():
            raise ValueError("step() called before reset(); call reset() first.")
        if self.u_mg2_constant is None:
            u = joint_commands(core, self._u, actions, (self.num_envs, 2),
                               "the joint actions [u_mg1, u_mg2] of every vehicle", _ACTION_NAMES)
        else:
            u = single_commands(core, self._u, actions, (self.num_envs, 1), "the actions [u_mg1] of every vehicle",
                                self.u_mg2_constant, _ACTION_NAMES[0])
        pending = np.flatnonzero(self._autoreset_envs)
        if pending.size:
            # NEXT_STEP: these vehicles only reset. The core steps every vehicle at once, so they are reset,
            # stepped with the rest and reset again from the same generator state: the episode they start
            # is the one a single reset gives (BatchedCore.reset records each vehicle's state to replay it).
            core.reset(pending, [self._rngs[i] for i in pending.tolist()])
        core.advance(u[:, 0], u[:, 1])
        obs = core.observe()
        reward = core.single_reward()
        terminated = core.failed.copy()
        truncated = core.truncated
        infos = self._infos()
        if pending.size:
            for i in pending.tolist():
                self._rngs[i].bit_generator.state = core.rng_state_at_reset[i]
            core.reset(pending, [self._rngs[i] for i in pending.tolist()])
            self._reset_rows(pending, obs, infos)
            reward[pending] = 0.0
            terminated[pending] = False
            truncated[pending] = False
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset_envs = done
        elif done.any():
            idx = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in idx.tolist():
                final_obs[i] = obs[i].copy()
            final_info = self._infos(idx)
            core.reset(idx, [self._rngs[i] for i in idx.tolist()])
            self._reset_rows(idx, obs, infos)
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return obs, reward, terminated, truncated, infos

    def _reset_rows(self, idx: np.ndarray, obs: np.ndarray, infos: dict[str, Any]) -> None:
        """Write the just-reset vehicles ``idx``'s observation and reset info into a step's outputs."""
        obs[idx] = self.core.observe()[idx]
        reset_info = self.core.info_arrays()
        for key, value in reset_info.items():
            infos[key][idx] = value[idx]


class MultiModePHEVJointVectorEnv(_VectorBase):
    """``num_envs`` vehicles of :class:`MultiModePHEVJointEnv` stepped together (``make_vec`` of
    ``phev_marl/MultiModePHEV-Joint-v0`` with ``vectorization_mode="vector_entry_point"``).

    Arguments: ``num_envs``, ``autoreset_mode`` (``AutoresetMode.NEXT_STEP``, the default, or
    ``SAME_STEP``; see ``_VectorBase``) and those of :class:`MultiModePHEVJointEnv` (no ``render_mode``),
    checked by the core.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import phev_marl.envs  # registers the ids
        >>> envs = gym.make_vec("phev_marl/MultiModePHEV-Joint-v0", num_envs=3, vectorization_mode="vector_entry_point",
        ...                     cycle="udds")
        >>> obs, info = envs.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = envs.step(np.zeros((3, 2), np.float32))
        >>> obs.shape, reward.shape
        ((3, 5), (3,))
    """

    _N_ACTIONS = 2

    def __init__(self, num_envs: int = 1, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **env_kwargs: Any) -> None:
        self.u_mg2_constant: float | None = None
        super().__init__(num_envs, _one_actor_kwargs("Joint vector", env_kwargs, ("render_mode",)), autoreset_mode)
        check_one_actor(self.core.observation, "joint vector env")


class MultiModePHEVSingleVectorEnv(_VectorBase):
    """``num_envs`` vehicles of :class:`MultiModePHEVSingleEnv` stepped together (``make_vec`` of
    ``phev_marl/MultiModePHEV-Single-v0`` with ``vectorization_mode="vector_entry_point"``).

    Arguments: ``num_envs``, ``autoreset_mode`` (as :class:`MultiModePHEVJointVectorEnv`) and those of
    :class:`MultiModePHEVSingleEnv` (no ``render_mode``), checked by the core.
    """

    _N_ACTIONS = 1

    def __init__(self, num_envs: int = 1, u_mg2_constant: float = 1.0,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **env_kwargs: Any) -> None:
        self.u_mg2_constant = finite_number("u_mg2_constant", u_mg2_constant, low=-1.0, high=1.0)
        super().__init__(num_envs, _one_actor_kwargs("Single vector", env_kwargs, ("render_mode",)), autoreset_mode)
