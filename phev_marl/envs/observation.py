"""The one observation builder: which features an agent sees and how each is scaled.

Every view of the env (PettingZoo, Gymnasium, the batched TorchRL and Gymnasium vector envs) and the
learned-policy controller (:class:`phev_marl.train.policy.PolicyController`, which drives
:func:`phev_marl.sim.simulate`) build observations with :class:`ObservationLayout`, so training and
evaluation cannot drift apart. The features and their scaling are documented in the env card
(:class:`phev_marl.envs.multimode_phev.MultiModePHEVEnv`).

Example:
    >>> import numpy as np
    >>> from phev_marl.sim import load_vehicle
    >>> layout = ObservationLayout(["t_dem", "soc"], load_vehicle())
    >>> out = np.zeros((1, layout.size), np.float32)
    >>> layout.cycle_features(out, np.array([0.0]), np.array([0.0]), np.array([0.0]), 0, 10)
    >>> layout.state_features(out, np.array([0.29]), np.array([0.28]), np.zeros((1, 2)))
    >>> [round(float(v), 3) for v in out[0]]
    [0.0, 0.1]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: this module imports numpy alone (an exported policy's layout, docs/deployment.md)
    from phev_marl.sim.params import Vehicle

__all__ = ["ACCEL_REF_MPS2", "AGENT_FEATURES", "DEFAULT_OBSERVATION", "OBSERVATION_FEATURES", "SOC_OBS_SCALE",
           "ObservationLayout", "check_one_actor", "resolve_observation"]

OBSERVATION_FEATURES: dict[str, int] = {
    "t_dem": 1, "soc": 1, "speed": 1, "accel": 1, "prev_actions": 2, "progress": 1, "engine_on": 1,
    "agent_id": 1, "own_prev_action": 1,
}
"""Observation feature name -> number of entries it adds."""

AGENT_FEATURES: tuple[str, ...] = ("agent_id", "own_prev_action")
"""The features that differ between the agents ``mg1`` and ``mg2`` (every other one is the same for
both): ``agent_id`` (-1 for mg1, +1 for mg2) and ``own_prev_action`` (the agent's own last applied
action). They let a library that shares one policy between the agents tell them apart."""

AGENT_ID: tuple[float, float] = (-1.0, 1.0)
"""The ``agent_id`` feature of mg1 and mg2."""

DEFAULT_OBSERVATION: tuple[str, ...] = ("t_dem", "soc")
"""The paper's state (eq. 18): ``[T_dem, SoC]``."""

SOC_OBS_SCALE: float = 0.1
"""SoC deviation from ``soc_ref`` that maps to +-1 in the ``soc`` feature (clipped beyond)."""

ACCEL_REF_MPS2: float = 4.0
"""Acceleration that maps to 1 in the ``accel`` feature, m/s^2 (clipped beyond)."""


def resolve_observation(observation: Sequence[str] | None) -> tuple[str, ...]:
    """The validated feature names (``None``: :data:`DEFAULT_OBSERVATION`); ValueError naming the problem."""
    if observation is None:
        return DEFAULT_OBSERVATION
    if isinstance(observation, str) or not isinstance(observation, Sequence):
        raise ValueError(
            f"observation must be a list of feature names such as ['t_dem', 'soc', 'speed'], got {observation!r}; "
            f"features: {list(OBSERVATION_FEATURES)}."
        )
    names = tuple(observation)
    if not names:
        raise ValueError(f"observation must name at least one feature out of {list(OBSERVATION_FEATURES)}.")
    for name in names:
        if name not in OBSERVATION_FEATURES:
            raise ValueError(f"unknown observation feature {name!r}; choose from {list(OBSERVATION_FEATURES)}.")
    if len(set(names)) != len(names):
        raise ValueError(f"observation lists a feature twice: {list(names)}; name each feature once.")
    return names


def check_one_actor(names: Sequence[str], view: str) -> None:
    """ValueError if an env with one actor for both commands (``view``) is asked for an agent feature."""
    bad = [name for name in names if name in AGENT_FEATURES]
    if bad:
        raise ValueError(
            f"observation features {bad} tell the two agents of multimode_phev_v0 apart; the {view} has one actor "
            "for both commands: drop them (prev_actions gives it both last actions)."
        )


class ObservationLayout:
    """Where each feature sits in the observation vector, and its scaling.

    Cycle features (``t_dem``, ``speed``, ``accel``, ``progress``) depend only on the cycle and the
    step index; state features (``soc``, ``prev_actions``) on the vehicle's state. The envs tabulate
    the cycle features once per cycle (:meth:`cycle_table`); a controller computes them per step
    from the same inputs with the same function, :meth:`cycle_features`.

    Args:
        observation: feature names (validated; ``None`` = the paper's ``["t_dem", "soc"]``).
        vehicle: the vehicle; it sets ``T_ref`` (the wheel torque at full MG2 plus full engine
            torque) and ``v_ref`` (the top speed MG2 allows).
    """

    def __init__(self, observation: Sequence[str] | None, vehicle: Vehicle) -> None:
        self.names = resolve_observation(observation)
        self.index: dict[str, int] = {}
        n = 0
        for name in self.names:
            self.index[name] = n
            n += OBSERVATION_FEATURES[name]
        self.size = n
        d = vehicle.driveline
        self.t_ref_nm = float(d.mg2_to_wheel_ratio * np.max(vehicle.mg2.max_torque.y)
                              + d.engine_to_wheel_ratio * np.max(vehicle.engine.max_torque.y))
        self.v_ref_mps = float(vehicle.max_vehicle_speed_mps)
        self._i_soc = self.index.get("soc", -1)
        self._i_prev = self.index.get("prev_actions", -1)
        self._i_engine = self.index.get("engine_on", -1)
        self._i_agent = self.index.get("agent_id", -1)
        self._i_own = self.index.get("own_prev_action", -1)
        self.agent_specific = self._i_agent >= 0 or self._i_own >= 0
        """Whether the two agents' observations differ (an :data:`AGENT_FEATURES` entry is observed)."""

    def cycle_features(self, out: np.ndarray, t_dem_nm: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray,
                       k: np.ndarray | int, n_steps: int) -> None:
        """Write the cycle features of step ``k`` (of ``n_steps``) into ``out`` (rows, :attr:`size`).

        ``t_dem_nm``, ``speed_mps`` (step mean speed) and ``accel_mps2`` have one value per row; ``k``
        is one step index per row or one for all. The other columns are left as they are.
        """
        idx = self.index
        if "t_dem" in idx:
            out[:, idx["t_dem"]] = np.clip(t_dem_nm / self.t_ref_nm, -1.0, 1.0)
        if "speed" in idx:
            out[:, idx["speed"]] = np.clip(speed_mps / self.v_ref_mps, -1.0, 1.0)
        if "accel" in idx:
            out[:, idx["accel"]] = np.clip(accel_mps2 / ACCEL_REF_MPS2, -1.0, 1.0)
        if "progress" in idx:
            out[:, idx["progress"]] = np.clip(2.0 * np.asarray(k, dtype=np.float64) / n_steps - 1.0, -1.0, 1.0)

    def cycle_table(self, t_dem_nm: np.ndarray, step_speed_mps: np.ndarray, accel_mps2: np.ndarray,
                    final_speed_mps: float) -> np.ndarray:
        """Rows ``0..T`` of the cycle features (float32, state columns 0).

        Row ``k < T`` shows step ``k`` about to be driven; row ``T`` (after the last step) shows a
        standstill: zero demand and acceleration, the final sample speed, progress 1.
        """
        steps = int(t_dem_nm.shape[0])
        table = np.zeros((steps + 1, self.size), dtype=np.float32)
        self.cycle_features(table[:steps], t_dem_nm, step_speed_mps, accel_mps2, np.arange(steps), steps)
        last = table[steps:]
        self.cycle_features(last, np.zeros(1), np.array([final_speed_mps]), np.zeros(1), steps, steps)
        return table

    def state_features(self, out: np.ndarray, soc: np.ndarray, soc_ref: np.ndarray, prev_u: np.ndarray,
                       engine_on: np.ndarray | None = None) -> None:
        """Write the state features into ``out`` (rows, :attr:`size`): SoC relative to its target, the
        last applied commands ``prev_u`` (rows, 2) and whether the engine ran in the last step
        (``engine_on``, bool per row: +1 on, -1 off; a start costs fuel, docs/env.md). The agent
        features are those of ``mg1`` (:meth:`agent_features` writes another agent's)."""
        if self._i_soc >= 0:
            # NaN only after a failure (np.clip keeps it).
            out[:, self._i_soc] = np.clip((soc - soc_ref) / SOC_OBS_SCALE, -1.0, 1.0)
        if self._i_prev >= 0:
            out[:, self._i_prev:self._i_prev + 2] = prev_u
        if self._i_engine >= 0:
            out[:, self._i_engine] = np.where(engine_on, 1.0, -1.0) if engine_on is not None else -1.0
        if self.agent_specific:
            self.agent_features(out, 0, prev_u)

    def agent_features(self, out: np.ndarray, agent: int, prev_u: np.ndarray) -> None:
        """Write the :data:`AGENT_FEATURES` of ``agent`` (0: mg1, 1: mg2) into ``out`` (rows, :attr:`size`):
        ``agent_id`` and the agent's own column of ``prev_u`` (rows, 2)."""
        if self._i_agent >= 0:
            out[:, self._i_agent] = AGENT_ID[agent]
        if self._i_own >= 0:
            out[:, self._i_own] = prev_u[:, agent]

    def agent_observations(self, obs: np.ndarray, prev_u: np.ndarray) -> np.ndarray:
        """Both agents' observations (rows, 2, :attr:`size`) from mg1's ``obs`` (rows, :attr:`size`)."""
        both = np.repeat(obs[:, None, :], 2, axis=1)
        if self.agent_specific:
            self.agent_features(both[:, 1], 1, prev_u)
        return both
