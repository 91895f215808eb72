"""The multi-mode PHEV energy-management environment ``multimode_phev_v0``: a PettingZoo ParallelEnv.

:class:`MultiModePHEVEnv` is the N = 1 view of the batched env core
(:class:`~phev_marl.envs.core.BatchedCore`), which holds the validation, the cycle demand, the
observation table, the simulator, the rewards and the info; the Gymnasium envs
(:mod:`phev_marl.envs.gym_envs`) and the batched TorchRL env (:mod:`phev_marl.envs.torchrl_env`) are
views of the same core. No physics lives here: every step is one call of the simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo.utils.env import ParallelEnv

from phev_marl.envs.actions import action_array, action_value
from phev_marl.envs.core import AGENTS, INFO_KEYS, BatchedCore, load_generator_states as _load_rngs
from phev_marl.envs.options import EnvOptions
from phev_marl.envs.rules import MG1_ON_THRESHOLD, sim_commands
from phev_marl.envs.render import RENDER_FPS, RENDER_MODES, Rendering
from phev_marl.envs.observation import ACCEL_REF_MPS2, OBSERVATION_FEATURES, SOC_OBS_SCALE
from phev_marl.sim.params import Vehicle

__all__ = [
    "ACCEL_REF_MPS2",
    "AGENTS",
    "INFO_KEYS",
    "MG1_ON_THRESHOLD",
    "OBSERVATION_FEATURES",
    "SOC_OBS_SCALE",
    "MultiModePHEVEnv",
    "action_array",
    "sim_commands",
]


_AGENT_NAMES: tuple[str, str] = ("agent 'mg1'", "agent 'mg2'")


class MultiModePHEVEnv(ParallelEnv):
    """``multimode_phev_v0``: two agents share the energy management of a multi-mode (i-MMD) PHEV.

    The car drives a speed trace exactly (the simulator's feasibility layer closes any gap with the
    engine, the brakes or a recorded shortfall); the agents decide *how* the demand is met. ``mg1``
    commands MG1, i.e. how hard the engine is loaded (generation in series mode, load or assist in
    parallel mode); ``mg2`` commands MG2's traction torque, which also decides when the clutch closes
    (the engine joins in parallel when MG2 leaves part of the demand, eq. 20). The paper is Hua et al.
    (2023), Applied Energy 348, 121320; the model is described in docs/model.md.

    **The env card is docs/env.md** (one place for it): the action and observation spaces and every
    observation feature with its scaling ("Actions", "Observations"), the rewards (eq. 24-26 in kW,
    :mod:`phev_marl.envs.rewards`) and the calibration of their defaults ("Rewards"), the starting
    state, the episode end (every agent truncated together after the cycle's last step), the info keys
    (:data:`INFO_KEYS`) and the batched views. In short: ``possible_agents == ["mg1", "mg2"]``, both act
    every step; each action is ``Box(-1, 1, (1,), float32)`` (outside values clipped and counted in
    ``info["action_clipped"]``; NaN, inf, a wrong shape or a wrong agent key raise ``ValueError``
    naming the agent); each observation is ``Box(-1, 1, (n,), float32)``, the features named in
    ``observation``, the same for both agents except ``agent_id`` and ``own_prev_action`` (for
    libraries that share one policy between the agents; docs/env.md, "Parameter sharing").

    Args:
        options: the env's options, an :class:`~phev_marl.envs.options.EnvOptions` (every option, its
            unit, default and meaning: docs/env.md, "Options"); default: the product's default env,
            the one ``phev-marl train`` trains.
        preset: instead of ``options``, a preset name of :data:`~phev_marl.envs.options.PRESETS`
            (``"default"``, ``"paper"``: the paper's literal env).
        vehicle: ``None`` (the reference car), a shipped vehicle name, a TOML path or a
            :class:`~phev_marl.sim.Vehicle`.
        soc_window: ``None`` (the vehicle's, 0.15-0.85 for the reference car) or ``(soc_min, soc_max)``.
        **overrides: single options changed over ``options`` or the preset, e.g. ``relevance_ratio=0.4``
            (an unknown name is an error naming it).
        render_mode: ``None``, ``"ansi"`` (``render()`` returns one status line), ``"rgb_array"`` (a
            (400, 640, 3) uint8 frame: SoC trace, engine operating point on its BSFC map, mode, power
            flow; :mod:`phev_marl.envs.render`) or ``"human"`` (that frame in a matplotlib window).

    Version history:
        * v0: rewards eq. 24-26 in kW; MG1 action as a load fraction; SoC observed relative to
          ``soc_ref``; potential-based SoC shaping. Its defaults are the options ``phev-marl train``
          trains (:class:`~phev_marl.envs.options.EnvOptions`); ``preset="paper"`` is the paper's env.

    Example:
        >>> import numpy as np
        >>> from phev_marl.envs import multimode_phev_v0
        >>> env = multimode_phev_v0.parallel_env(cycle="udds", initial_soc=0.3)
        >>> obs, infos = env.reset(seed=0)
        >>> obs["mg1"].shape, env.agents  # the default observation: t_dem, soc, speed, accel, engine_on
        ((5,), ['mg1', 'mg2'])
        >>> act = {"mg1": np.array([0.0], np.float32), "mg2": np.array([1.0], np.float32)}
        >>> obs, rewards, terminations, truncations, infos = env.step(act)
        >>> sorted(rewards), truncations["mg1"]
        (['mg1', 'mg2'], False)
    """

    metadata = {"name": "multimode_phev_v0", "render_modes": RENDER_MODES, "render_fps": RENDER_FPS,
                "is_parallelizable": True}

    def __init__(self, options: EnvOptions | None = None, *, preset: str | None = None,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        self.core = BatchedCore(1, options, preset=preset, vehicle=vehicle, soc_window=soc_window, **overrides)
        self.options = self.core.options
        """The env's options (:class:`~phev_marl.envs.options.EnvOptions`)."""
        self._rendering = Rendering(self.core, render_mode)  # ValueError naming the modes
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        obs_space = gymnasium.spaces.Box(-1.0, 1.0, (self.core.obs_size,), np.float32)
        self.observation_spaces = {a: obs_space for a in AGENTS}
        self.action_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32) for a in AGENTS}
        self.state_space = obs_space  # the observation already is the global state
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._u = self.core._u  # the core's own commands: its compiled step's fast call
        self._agent_specific = self.core.layout.agent_specific

    # -- PettingZoo API --------------------------------------------------------------------------

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (seeded by ``reset(seed=...)``); drives the cycle order and initial SoC."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @property
    def cycle(self) -> Any:
        """The cycle driven this episode (a :class:`~phev_marl.cycles.DriveCycle`; None before reset)."""
        return self.core.cycle_of(0)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}.") from None

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}.") from None

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, float]]]:
        """Start an episode. ``seed`` reseeds ``np_random``; ``options`` is accepted and unused."""
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self.core.reset([0], [self.np_random])
        self._rendering.update()
        self.agents = list(AGENTS)
        obs = self.core.observe()[0]
        info = self.core.info(0)
        return {"mg1": obs, "mg2": self._mg2_observation(obs)}, {"mg1": info, "mg2": dict(info)}

    def _mg2_observation(self, obs: np.ndarray) -> np.ndarray:
        """mg2's observation: mg1's (``obs``) with mg2's agent features, if any are observed."""
        obs2 = obs.copy()
        if self._agent_specific:
            self.core.layout.agent_features(obs2[None], 1, self.core.prev_u)
        return obs2

    def step(self, actions: dict[str, np.ndarray]):
        """Apply both agents' actions to one 1 s step of the cycle."""
        core = self.core
        if not self.agents:
            raise ValueError("step() called with no live agents (the episode has ended); call reset() first.")
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{'mg1': array, 'mg2': array}}, got {type(actions).__name__}.")
        if len(actions) != 2 or "mg1" not in actions or "mg2" not in actions:
            missing = [a for a in AGENTS if a not in actions]
            unknown = [a for a in actions if a not in AGENTS]
            raise ValueError(
                f"actions must have exactly the keys {list(AGENTS)}; missing {missing}, unknown {unknown}."
            )
        u = self._u
        u[0, 0] = action_value(_AGENT_NAMES[0], actions["mg1"])
        u[0, 1] = action_value(_AGENT_NAMES[1], actions["mg2"])
        core.drive(u, _AGENT_NAMES, 2)  # checks, clips and counts both actions
        self._rendering.update()
        obs, info1, (r1, r2, _, r_local_mg2), failed, end = core.last_step(0)
        info2 = info1.copy()
        info2["r_local"] = r_local_mg2
        if failed or end:
            self.agents = []
        return ({"mg1": obs, "mg2": self._mg2_observation(obs)}, {"mg1": r1, "mg2": r2},
                {"mg1": failed, "mg2": failed}, {"mg1": end, "mg2": end}, {"mg1": info1, "mg2": info2})

    def episode_state(self) -> dict[str, Any]:
        """The running episode, to continue it later in another env of the same options
        (:meth:`load_episode_state`): the core's state (:meth:`BatchedCore.state_dict
        <phev_marl.envs.core.BatchedCore.state_dict>`), the live agents and the generator's state."""
        return {"core": self.core.state_dict(), "agents": list(self.agents),
                "rngs": [self.np_random.bit_generator.state]}

    def load_episode_state(self, state: dict[str, Any]) -> None:
        """Continue the episode :meth:`episode_state` returned: the next ``step`` is the one the saved
        env would have driven, with the same draws at the next ``reset``.

        Raises:
            ValueError: a state of another env (naming the entry).
        """
        agents = list(state["agents"])
        if any(a not in AGENTS for a in agents):
            raise ValueError(f"episode state entry 'agents': expected names of {list(AGENTS)}, got {agents}.")
        _load_rngs([self.np_random], state["rngs"])
        self.core.load_state_dict(state["core"])
        self.agents = agents

    def state(self) -> np.ndarray:
        """The global state: the (shared) observation."""
        return self.core.observe()[0]

    def render(self) -> str | np.ndarray | None:
        """``"ansi"``: one status line; ``"rgb_array"``: the frame (:mod:`phev_marl.envs.render`), (400, 640, 3)
        uint8; ``"human"``: the frame in a window (shown at every step; a warning where no display exists)."""
        return self._rendering.render()

    def close(self) -> None:
        self._rendering.close()
