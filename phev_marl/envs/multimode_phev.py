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

from phev_marl.envs.core import (DEFAULT_ALPHA, DEFAULT_BETA_HIGH, DEFAULT_BETA_LOW, DEFAULT_CYCLE,
                                 DEFAULT_EQUIVALENCE_FACTOR,
                                 DEFAULT_INITIAL_SOC, DEFAULT_MG1_MIN_LOAD, DEFAULT_RELEVANCE_RATIO,
                                 DEFAULT_SOC_SHAPING, AGENTS, INFO_KEYS, MG1_ON_THRESHOLD, BatchedCore, action_array,
                                 sim_commands)
from phev_marl.envs.render import RENDER_FPS, RENDER_MODES, Rendering
from phev_marl.envs.observation import ACCEL_REF_MPS2, DEFAULT_OBSERVATION, OBSERVATION_FEATURES, SOC_OBS_SCALE
from phev_marl.sim.params import Vehicle

__all__ = [
    "ACCEL_REF_MPS2",
    "AGENTS",
    "DEFAULT_OBSERVATION",
    "INFO_KEYS",
    "MG1_ON_THRESHOLD",
    "OBSERVATION_FEATURES",
    "SOC_OBS_SCALE",
    "MultiModePHEVEnv",
    "action_array",
    "sim_commands",
]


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
        cycle: ``"learning"`` (default; reshuffled at every reset), ``"learning_fixed"`` (phases in the
            paper's order), a shipped cycle name, a CSV path or a :class:`~phev_marl.cycles.DriveCycle`.
        initial_soc: SoC at reset, a float or a ``(low, high)`` range sampled uniformly; inside the
            SoC window.
        vehicle: ``None`` (the reference car), a shipped vehicle name or a
            :class:`~phev_marl.sim.Vehicle`.
        soc_window: ``None`` (the vehicle's, 0.15-0.85 for the reference car) or ``(soc_min, soc_max)``.
        observation: feature names (docs/env.md, "Observations"); default ``["t_dem", "soc"]``.
        alpha: power scaling, 1/kW (> 0), default 0.1.
        beta_low: SoC weight below ``soc_ref`` (>= 0), default 300.
        relevance_ratio: ``R_rel`` (>= 0), default 0.2 (the paper's best).
        soc_ref: SoC target inside the window; ``None`` = the episode's initial SoC.
        soc_ref_offset: with ``soc_ref=None``, each episode's target is its initial SoC plus a uniform
            draw in ``[-soc_ref_offset, soc_ref_offset]`` (in [0, 0.1]; a training aid: every episode
            opens with a deviation to correct); default 0.
        reward_includes_motor_losses: add MG1, MG2 and brake losses to ``P_loss``; default False (paper).
        soc_shaping: discount ``g`` of the potential-based shaping of the SoC term (0 = off, the
            paper's literal reward); default 0.99, the learners' ``gamma``.
        mg1_start_threshold: MG1 load fraction that starts a stopped engine in series (hysteresis;
            a running engine keeps generating down to ``MG1_ON_THRESHOLD``), in [0.02, 0.5]; default
            0.02 (no hysteresis). See :func:`sim_commands`.
        mg1_min_load: MG1's generating command is ``mg1_min_load + (1 - mg1_min_load) * g``, in [0, 0.9];
            default 0 (the load fraction itself).
        mg1_min_on_s: least run time of a started engine, 1 s steps in [0, 600]: until then MG1
            keeps generating (at least at ``MG1_ON_THRESHOLD``) whatever ``mg1`` asks; default 0
            (none, the paper). The rule-based and ECMS controllers hold a started engine 30 s.
        braking_soc: the SoC term and the ``soc`` feature see the SoC plus what an all-electric stop
            from the current speed would return (:meth:`~phev_marl.sim.Vehicle.braking_soc`; 0.0105 at
            120 km/h for the reference car), so a policy holds the charge that braking brings back and
            ends a cycle, at a standstill, at its target; default False (the paper: the SoC itself).
        charge_ceiling: ``None`` (default, the paper) or ``c`` in (0.003, 0.1]: the engine may not charge
            the battery while the SoC plus what an electric stop from the current speed would return
            is at or above the target plus ``c`` (MG1 idle, MG2 not below 0), until it falls
            :data:`~phev_marl.envs.core.CHARGE_CEILING_BAND` below that again
            (:func:`~phev_marl.envs.core.charge_guard`; docs/env.md, "Charge ceiling").
        mg1_start_cost: add the start's fuel energy (``-alpha * start loss``) to ``r_local_mg1`` too, so
            that MG1, which decides the series starts, sees their whole cost (with ``R_rel = 0.2`` it
            sees a fifth of it through ``r_global``); default False.
        beta_high: SoC weight above ``soc_ref`` (>= 0), default 0 (the paper's eq. 23): a surplus is
            charged like a deficit (see :func:`~phev_marl.envs.rewards.soc_local_term`).
        equivalence_factor: price ``s`` of the cells' chemical energy in ``r_global``, in [0, 20]:
            ``r_global = -alpha * (P_loss + (s - 1) * P_batt)``; default 1 (the paper's eq. 25). With
            ``reward_includes_motor_losses`` it is ECMS's equivalent fuel power less the wheel power
            (:func:`~phev_marl.envs.rewards.global_term`).
        mg2_soc_term: add the SoC term (eq. 23, with its shaping and ``beta_high``) to ``r_local_mg2``
            too; default False (the paper: MG2's local term is the engine loss alone). MG2 charges the
            battery as well (regenerating, and loading the engine in parallel mode), and without it
            its reward prices that charge only through ``R_rel * r_global``.
        render_mode: ``None``, ``"ansi"`` (``render()`` returns one status line), ``"rgb_array"`` (a
            (400, 640, 3) uint8 frame: SoC trace, engine operating point on its BSFC map, mode, power
            flow; :mod:`phev_marl.envs.render`) or ``"human"`` (that frame in a matplotlib window).

    Version history:
        * v0: initial version (rewards eq. 24-26 in kW; MG1 action as a load
          fraction; SoC observed relative to ``soc_ref``; potential-based SoC shaping).

    Example:
        >>> import numpy as np
        >>> from phev_marl.envs import multimode_phev_v0
        >>> env = multimode_phev_v0.parallel_env(cycle="udds", initial_soc=0.3)
        >>> obs, infos = env.reset(seed=0)
        >>> obs["mg1"].shape, env.agents
        ((2,), ['mg1', 'mg2'])
        >>> act = {"mg1": np.array([0.0], np.float32), "mg2": np.array([1.0], np.float32)}
        >>> obs, rewards, terminations, truncations, infos = env.step(act)
        >>> sorted(rewards), truncations["mg1"]
        (['mg1', 'mg2'], False)
    """

    metadata = {"name": "multimode_phev_v0", "render_modes": RENDER_MODES, "render_fps": RENDER_FPS,
                "is_parallelizable": True}

    def __init__(self, cycle: str | Any = DEFAULT_CYCLE, initial_soc: float | Sequence[float] = DEFAULT_INITIAL_SOC,
                 vehicle: Vehicle | str | None = None, soc_window: Sequence[float] | None = None,
                 observation: Sequence[str] | None = None, alpha: float = DEFAULT_ALPHA, beta_low: float = DEFAULT_BETA_LOW,
                 relevance_ratio: float = DEFAULT_RELEVANCE_RATIO, soc_ref: float | None = None,
                 reward_includes_motor_losses: bool = False, soc_shaping: float = DEFAULT_SOC_SHAPING,
                 mg1_start_threshold: float = MG1_ON_THRESHOLD, mg1_min_load: float = DEFAULT_MG1_MIN_LOAD,
                 mg1_start_cost: bool = False, beta_high: float = DEFAULT_BETA_HIGH,
                 equivalence_factor: float = DEFAULT_EQUIVALENCE_FACTOR, mg2_soc_term: bool = False,
                 mg1_min_on_s: int = 0, braking_soc: bool = False, soc_ref_offset: float = 0.0,
                 charge_ceiling: float | None = None, render_mode: str | None = None) -> None:
        self.core = BatchedCore(1, cycle=cycle, initial_soc=initial_soc, vehicle=vehicle, soc_window=soc_window,
                                observation=observation, alpha=alpha, beta_low=beta_low,
                                relevance_ratio=relevance_ratio, soc_ref=soc_ref,
                                reward_includes_motor_losses=reward_includes_motor_losses, soc_shaping=soc_shaping,
                                mg1_start_threshold=mg1_start_threshold, mg1_min_load=mg1_min_load,
                                mg1_start_cost=mg1_start_cost, beta_high=beta_high,
                                equivalence_factor=equivalence_factor, mg2_soc_term=mg2_soc_term,
                                mg1_min_on_s=mg1_min_on_s, braking_soc=braking_soc, soc_ref_offset=soc_ref_offset,
                                charge_ceiling=charge_ceiling)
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
        self._u = np.zeros((1, 2))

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
        layout = self.core.layout
        if layout.agent_specific:
            layout.agent_features(obs2[None], 1, self.core.prev_u)
        return obs2

    def step(self, actions: dict[str, np.ndarray]):
        """Apply both agents' actions to one 1 s step of the cycle."""
        core = self.core
        if not self.agents:
            raise ValueError("step() called with no live agents (the episode has ended); call reset() first.")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{'mg1': array, 'mg2': array}}, got {type(actions).__name__}.")
        if len(actions) != 2 or "mg1" not in actions or "mg2" not in actions:
            missing = [a for a in AGENTS if a not in actions]
            unknown = [a for a in actions if a not in AGENTS]
            raise ValueError(
                f"actions must have exactly the keys {list(AGENTS)}; missing {missing}, unknown {unknown}."
            )
        u = self._u
        u[0, 0] = action_array("agent 'mg1'", actions["mg1"], (1,))[0]
        u[0, 1] = action_array("agent 'mg2'", actions["mg2"], (1,))[0]
        u = core.check_actions(u, ("agent 'mg1'", "agent 'mg2'"))
        core.advance(u[:, 0], u[:, 1])
        self._rendering.update()
        r1, r2 = core.agent_rewards()
        obs = core.observe()[0]
        info1 = core.info(0)
        info2 = dict(info1)
        info2["r_local"] = float(core.r_local_mg2[0])
        failed = bool(core.failed[0])
        end = bool(core.truncated[0])
        if failed or end:
            self.agents = []
        return ({"mg1": obs, "mg2": self._mg2_observation(obs)}, {"mg1": float(r1[0]), "mg2": float(r2[0])},
                {"mg1": failed, "mg2": failed}, {"mg1": end, "mg2": end}, {"mg1": info1, "mg2": info2})

    def state(self) -> np.ndarray:
        """The global state: the (shared) observation."""
        return self.core.observe()[0]

    def render(self) -> str | np.ndarray | None:
        """``"ansi"``: one status line; ``"rgb_array"``: the frame (:mod:`phev_marl.envs.render`), (400, 640, 3)
        uint8; ``"human"``: the frame in a window (shown at every step; a warning where no display exists)."""
        return self._rendering.render()

    def close(self) -> None:
        self._rendering.close()
