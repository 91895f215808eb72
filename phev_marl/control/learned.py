"""Learned policies as ``simulate`` controllers: the observation and the driving rules every learned controller shares.

:class:`LearnedController` builds each observation with the environment's own
:class:`~phev_marl.envs.observation.ObservationLayout` (the features and scaling the agents saw in
training), turns the actions into the simulator's commands through the env's one
:class:`~phev_marl.envs.rules.DrivingRules` and keeps the last applied actions for the
``prev_actions`` feature. :class:`phev_marl.train.policy.PolicyController` (the torch actor of a run
directory) and :class:`phev_marl.control.exported.ExportedPolicy` (a file written by ``phev-marl
export``) only add how the actions are computed from an observation.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any

import numpy as np

from phev_marl.control.controller import BaseController
from phev_marl.envs.observation import AGENT_FEATURES, ObservationLayout
from phev_marl.envs.options import EnvOptions
from phev_marl.envs.rules import DrivingRules

if TYPE_CHECKING:  # annotations only: a learned controller imports with numpy alone (docs/deployment.md)
    from phev_marl.sim.params import Vehicle
    from phev_marl.sim.simulate import ControllerInput

__all__ = ["SYSTEMS", "LearnedController"]

SYSTEMS: tuple[str, ...] = ("multi", "single", "joint")
"""The learned systems: two agents (mg1, mg2), one agent for MG1 (MG2 by a fixed rule), one joint agent."""


class LearnedController(BaseController):
    """A learned deterministic policy as a simulator controller ``(ControllerInput) -> (u_mg1, u_mg2)``.

    Subclasses implement :meth:`actions` (observations ``(N, features)`` -> env actions ``(N, 2)``).

    Args:
        system: ``multi``, ``single`` or ``joint``.
        options: the env options the policy was trained with (:class:`~phev_marl.envs.options.EnvOptions`):
            its observation, fixed target (``soc_ref``), driving rules (the MG1 mapping, the engine's
            minimum run time) and ``braking_soc``; its ``charge_ceiling`` is applied at drive time
            (a supervisor, whether or not the training env applied it). Default: the default env's.
        mg2_rule: MG2's fixed command of the single-agent env (used for ``single`` and ``agent="mg1"``).
        agent: ``None`` (every learned output) or, for ``multi``, ``"mg1"`` / ``"mg2"``: keep that
            agent's output only; the other machine follows a fixed rule (MG2: ``mg2_rule``; MG1: idle).
        soc_ref_shift: where the target sits relative to each drive's initial SoC (negative: below),
            1; one value, or one per vehicle of a batched drive. 0 (default) is the env's target. The
            trainer calibrates it on the validation cases (``trainer.validation_ref_shifts``); it
            needs ``soc_ref=None``.
    """

    name = "learned"

    def __init__(self, system: str, options: EnvOptions | None = None, mg2_rule: float = 0.0,
                 agent: str | None = None, soc_ref_shift: float | np.ndarray = 0.0) -> None:
        super().__init__()
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {list(SYSTEMS)}, got {system!r}.")
        if agent is not None and (system != "multi" or agent not in ("mg1", "mg2")):
            raise ValueError(f"agent must be None, or 'mg1' / 'mg2' for a multi-agent run; got agent={agent!r} "
                             f"for a {system!r} run.")
        opts = EnvOptions() if options is None else options
        if not isinstance(opts, EnvOptions):
            raise ValueError(f"options must be a phev_marl.envs.EnvOptions, got {type(opts).__name__}.")
        self.system = system
        self.options = opts
        self.observation = opts.observation
        # The agents' observations differ only in the agent features (agent_id, own_prev_action).
        self.agent_specific = any(name in AGENT_FEATURES for name in self.observation)
        self.soc_ref = opts.soc_ref
        shift = np.asarray(soc_ref_shift, dtype=float)
        if not np.all(np.isfinite(shift)) or np.any(np.abs(shift) > 0.1) or shift.ndim > 1:
            raise ValueError(f"soc_ref_shift must be a number or a 1-D array within [-0.1, 0.1], got {soc_ref_shift!r}.")
        if opts.soc_ref is not None and np.any(shift != 0.0):
            raise ValueError(f"soc_ref_shift={soc_ref_shift!r} moves the target off each drive's initial SoC, but "
                             f"soc_ref={opts.soc_ref} fixes it; set one of them.")
        self.soc_ref_shift = float(shift) if shift.ndim == 0 else shift
        self.agent = agent
        self._mg2_rule = float(mg2_rule)
        self.braking_soc = opts.braking_soc  # the env's soc feature adds the SoC a stop would return
        self.charge_ceiling = opts.charge_ceiling  # the supervisor's ceiling (None: off)
        self._layout: ObservationLayout | None = None
        self._rules: DrivingRules | None = None
        self._prev = np.zeros((0, 2))
        self.decide_per_row = False
        """True: a batched drive computes each vehicle's actions from its own observation row alone
        (one :meth:`actions` call per row), so that each vehicle's decisions equal those of a drive of
        its own bit for bit (a float32 matrix product's round-off can depend on the batch size).
        ``phev_marl.evaluation`` sets it while it drives the cases of a comparison in one batch."""
        self._rows = slice(None)  # the observation rows being decided (one row with decide_per_row)

    # -- what subclasses provide -------------------------------------------------------------------

    @abc.abstractmethod
    def actions(self, x: np.ndarray) -> np.ndarray:
        """Deterministic env actions ``(N, 2)`` as [u_mg1, u_mg2] in [-1, 1] for observations ``x`` (N, features)."""

    def check_layout(self, layout: ObservationLayout) -> None:
        """Called at :meth:`reset` with the vehicle's layout (an exported policy checks its scaling)."""

    def _fixed_rules(self, out: np.ndarray) -> np.ndarray:
        """Apply MG2's rule (``single``, ``agent="mg1"``) or MG1 idle (``agent="mg2"``), then clip; in place."""
        if self.system == "single" or self.agent == "mg1":
            out[:, 1] = self._mg2_rule
        elif self.agent == "mg2":
            out[:, 0] = -1.0  # MG1 idle
        np.clip(out, -1.0, 1.0, out=out)
        return out

    # -- the controller ----------------------------------------------------------------------------

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        """Prepare the observation builder and the driving rules for ``vehicle`` (called by ``simulate``)."""
        super().reset(n, cycle, vehicle)
        self._layout = ObservationLayout(self.observation, vehicle)
        self.check_layout(self._layout)
        batch = isinstance(cycle, (list, tuple))  # simulate's batch of cycles: one per vehicle, equal steps
        self._n_steps = int(cycle[0].n_steps if batch else cycle.n_steps)
        # With braking_soc or a charge ceiling: the SoC an electric stop from each sample's speed
        # returns, as the env's (a batch: one column per vehicle).
        self._braking = None
        if self.braking_soc or self.charge_ceiling is not None:
            self._braking = (np.stack([vehicle.braking_soc(c.speed_mps) for c in cycle], axis=1) if batch
                             else vehicle.braking_soc(cycle.speed_mps))
        self._soc_seen = np.zeros(n)
        self._prev = np.zeros((n, 2))
        self._soc_ref = np.zeros(n)
        self._obs = np.zeros((n, self._layout.size), dtype=np.float32)
        self._u_rows = np.zeros((n, 2))
        self._rows = slice(None)
        self._rules = DrivingRules.from_options(n, self.options, self.charge_ceiling)

    def _observe_into(self, obs: ControllerInput) -> np.ndarray:
        rules = self._rules
        if obs.step == 0:
            # The env's default target: each episode's initial SoC (a fixed env.soc_ref overrides it).
            if self.soc_ref is None:  # calibrated: soc_ref_shift off the initial SoC (0: the env's target)
                np.add(obs.soc, self.soc_ref_shift, out=self._soc_ref)
            else:
                self._soc_ref[:] = self.soc_ref
        out = self._obs
        self._layout.cycle_features(out, obs.t_dem_nm, obs.speed_mps, obs.accel_mps2, obs.step, self._n_steps)
        if obs.last is None or obs.step == 0:
            rules.reset()
        else:  # the engine ran in the last step (the env's engine_on feature)
            rules.track(obs.last.mode >= 1)
        soc = obs.soc
        if self._braking is not None:  # the SoC plus a stop's return: the feature (braking_soc), the ceiling
            soc = np.add(obs.soc, self._braking[obs.step], out=self._soc_seen)
        self._layout.state_features(out, soc if self.braking_soc else obs.soc, self._soc_ref, self._prev,
                                    rules.engine_on)
        return out

    def observe(self, obs: ControllerInput) -> np.ndarray:
        """The (N, features) observations the env would show mg1 (and the single and joint actors) before
        step ``obs.step`` (a copy); :meth:`agent_observation` gives mg2's."""
        return self._observe_into(obs).copy()

    def agent_observation(self, x: np.ndarray, agent: int) -> np.ndarray:
        """Agent ``agent``'s (0: mg1, 1: mg2) observations from mg1's ``x`` (N, features), as the env shows them."""
        out = x.copy()
        self._layout.agent_features(out, agent, self._prev[self._rows])
        return out

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        if self._layout is None or self._prev.shape[0] != obs.soc.size:
            raise ValueError(f"{type(self).__name__}.reset(n, cycle, vehicle) must be called before the first step "
                             "(phev_marl.sim.simulate does this).")
        x = self._observe_into(obs)
        if self.decide_per_row and x.shape[0] > 1:
            u = self._u_rows
            for i in range(x.shape[0]):
                self._rows = slice(i, i + 1)
                u[i] = self.actions(x[self._rows])[0]
            self._rows = slice(None)
        else:
            u = self.actions(x)
        self._prev[:] = u
        # the env's driving rules, with the state they keep (the engine's, updated by the observation)
        self._u1[:], self._u2[:] = self._rules.commands(u[:, 0], u[:, 1], self._soc_seen, self._soc_ref)
        return self._u1, self._u2

    def __repr__(self) -> str:
        return f"{type(self).__name__}(system={self.system!r}, agent={self.agent!r})"
