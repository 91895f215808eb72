"""Trained policies as ``phev_marl.sim.simulate`` controllers, and loading them from a run directory.

:class:`PolicyController` drives the simulator with a learner's deterministic actor (no noise). It
builds each observation with the environment's own observation builder,
:class:`~phev_marl.envs.observation.ObservationLayout` (the same features and scaling the agents saw
in training), so evaluation and training cannot drift apart.

Example:
    >>> from phev_marl.sim import simulate
    >>> ctrl = load_controller("outputs/train/2026-01-01_00-00-00")  # doctest: +SKIP
    >>> simulate(ctrl, "wltc", 0.28).summary["fuel_corrected_l_per_100km"]  # doctest: +SKIP
    4.1
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from phev_marl.envs.core import MG1_ON_THRESHOLD, sim_commands
from phev_marl.envs.observation import ObservationLayout
from phev_marl.sim.simulate import ControllerInput

__all__ = ["PolicyController", "SUMMARY_KEYS", "checkpoint_path", "evaluate_run", "load_controller", "summary_of"]

SUMMARY_KEYS: tuple[str, ...] = ("fuel_l_per_100km", "fuel_corrected_l_per_100km", "fuel_total_l_per_100km",
                                 "fuel_total_corrected_l_per_100km", "engine_starts_per_km", "soc_end", "soc_error_pct")
"""The evaluation metrics recorded per cycle (``metrics.json`` ``eval``): the map's fuel (what the env's
reward and info see), the fuel with the engine starts' fuel (``fuel_total_*``, what ``compare`` ranks
on; docs/metrics.md), both also SoC-corrected, starts per km and the SoC."""

CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "last.pt"


def _single_env_mg2_command() -> float:
    """MG2's fixed command in ``MultiModePHEV-Single-v0`` (read from the env, not restated here)."""
    from phev_marl.envs.gym_envs import MultiModePHEVSingleEnv

    return float(inspect.signature(MultiModePHEVSingleEnv).parameters["u_mg2_constant"].default)


class PolicyController:
    """A deterministic learned policy as a simulator controller ``(ControllerInput) -> (u_mg1, u_mg2)``.

    The actor is run as plain per-agent MLPs (copies of the trained weights, see
    :meth:`~phev_marl.train.learners.Learner.actor_copies`) with ``TanhDelta``'s deterministic
    output ``low + (high - low) * (tanh(x) + 1) / 2``; a test checks it against the TorchRL policy.

    Args:
        actor_nets: one module per agent (``multi``: mg1, mg2) or one module (``single``, ``joint``).
        system: ``multi`` (two agents), ``single`` (u_mg1; MG2 by the env's rule) or ``joint``.
        observation: the observation features the policy was trained on.
        low, high: action bounds, broadcastable to each net's output.
        agent: ``None`` (every learned output) or, for ``multi``, ``"mg1"`` / ``"mg2"``: use that
            agent's actor only; the other machine follows a fixed rule (MG2: the single-agent env's
            constant command; MG1: 0, no generation).
        soc_ref: the env's fixed SoC target (None: each episode's initial SoC).
        mg1_start_threshold, mg1_min_load: the env's MG1 action mapping (:func:`~phev_marl.envs.core.sim_commands`).

    Example:
        >>> ctrl = controller_from_learner(learner)  # doctest: +SKIP
        >>> simulate(ctrl, "udds", 0.28).summary["soc_end"]  # doctest: +SKIP
    """

    def __init__(self, actor_nets: Sequence[torch.nn.Module], system: str, observation: Sequence[str],
                 low: torch.Tensor, high: torch.Tensor, agent: str | None = None,
                 soc_ref: float | None = None, mg1_start_threshold: float = MG1_ON_THRESHOLD,
                 mg1_min_load: float = 0.0) -> None:
        if agent is not None and (system != "multi" or agent not in ("mg1", "mg2")):
            raise ValueError(f"agent must be None, or 'mg1' / 'mg2' for a multi-agent run; got agent={agent!r} "
                             f"for a {system!r} run.")
        expected = 2 if system == "multi" else 1
        if len(actor_nets) != expected:
            raise ValueError(f"a {system!r} policy needs {expected} actor net(s), got {len(actor_nets)}.")
        self.actor_nets = list(actor_nets)
        self.system = system
        self.observation = tuple(observation)
        self.agent = agent
        self.soc_ref = soc_ref
        self.mg1_start_threshold = float(mg1_start_threshold)
        self.mg1_min_load = float(mg1_min_load)
        self._low = low.detach().float()
        self._high = high.detach().float()
        self._mg2_rule = _single_env_mg2_command()
        self._layout: ObservationLayout | None = None
        self._prev = np.zeros((0, 2))
        self._u1 = self._u2 = np.zeros(0)

    def reset(self, n: int, cycle: Any, vehicle: Any) -> None:
        """Prepare the observation builder for ``vehicle`` (called by ``simulate``)."""
        self._layout = ObservationLayout(self.observation, vehicle)
        self._n_steps = int(cycle.n_steps)
        self._prev = np.zeros((n, 2))
        self._soc_ref = np.zeros(n)
        self._u1, self._u2 = np.zeros(n), np.zeros(n)
        self._obs = np.zeros((n, self._layout.size), dtype=np.float32)
        self._engine_on = np.zeros(n, dtype=bool)

    def observe(self, obs: ControllerInput) -> np.ndarray:
        """The (N, features) observations the env would show before step ``obs.step``."""
        if obs.step == 0:
            # The env's default target: each episode's initial SoC (a fixed env.soc_ref overrides it).
            self._soc_ref[:] = obs.soc if self.soc_ref is None else self.soc_ref
        out = self._obs
        self._layout.cycle_features(out, obs.t_dem_nm, obs.speed_mps, obs.accel_mps2, obs.step, self._n_steps)
        if obs.last is None or obs.step == 0:
            self._engine_on[:] = False
        else:  # the engine ran in the last step (the env's engine_on feature)
            self._engine_on[:] = obs.last.mode >= 1
        self._layout.state_features(out, obs.soc, self._soc_ref, self._prev, self._engine_on)
        return out.copy()

    @torch.no_grad()
    def actions(self, x: np.ndarray) -> np.ndarray:
        """Deterministic actions for observations ``x`` (N, features): (N, 2) as [u_mg1, u_mg2]."""
        n = x.shape[0]
        obs = torch.from_numpy(x)
        out = np.empty((n, 2))
        if self.system == "multi":
            low, high = self._low.reshape(-1), self._high.reshape(-1)
            for i, net in enumerate(self.actor_nets):
                y = torch.tanh(net(obs)[:, 0])
                out[:, i] = (low[i] + (high[i] - low[i]) * (y + 1.0) / 2.0).numpy()
            if self.agent == "mg1":
                out[:, 1] = self._mg2_rule
            elif self.agent == "mg2":
                out[:, 0] = -1.0  # MG1 idle
        else:
            y = torch.tanh(self.actor_nets[0](obs))
            a = (self._low + (self._high - self._low) * (y + 1.0) / 2.0).numpy()
            if self.system == "single":
                out[:, 0] = a[:, 0]
                out[:, 1] = self._mg2_rule
            else:
                out[:, :] = a[:, :2]
        return np.clip(out, -1.0, 1.0)

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        if self._layout is None or self._prev.shape[0] != obs.soc.size:
            raise ValueError("PolicyController.reset(n, cycle, vehicle) must be called before the first step "
                             "(phev_marl.sim.simulate does this).")
        u = self.actions(self.observe(obs))
        self._prev[:] = u
        # the env's MG1 mapping, with the engine state the env keeps (set by observe)
        self._u1[:], self._u2[:] = sim_commands(u[:, 0], u[:, 1], self._engine_on, self.mg1_start_threshold,
                                                self.mg1_min_load)
        return self._u1, self._u2

    def __repr__(self) -> str:
        return f"PolicyController(system={self.system!r}, agent={self.agent!r})"


def summary_of(summary: dict[str, Any]) -> dict[str, float]:
    """The evaluation metrics (:data:`SUMMARY_KEYS`) of a ``simulate`` summary."""
    return {k: float(summary[k]) for k in SUMMARY_KEYS}


def checkpoint_path(run_dir: str | Path) -> Path:
    """Where a run keeps its latest checkpoint: ``<run_dir>/checkpoints/last.pt``."""
    return Path(run_dir) / CHECKPOINT_DIR / CHECKPOINT_NAME


def _load_run(run_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    from omegaconf import OmegaConf

    path = Path(run_dir)
    ckpt = checkpoint_path(path)
    if not path.is_dir():
        raise ValueError(f"run dir {str(path)!r} does not exist; pass the folder of a `phev-marl train` run.")
    if not ckpt.is_file():
        raise ValueError(f"run dir {str(path)!r} has no checkpoint ({CHECKPOINT_DIR}/{CHECKPOINT_NAME}); "
                         "train it first (phev-marl train hydra.run.dir=...) or pick a finished run.")
    cfg_file = path / "config.yaml"
    if not cfg_file.is_file():
        raise ValueError(f"run dir {str(path)!r} has no config.yaml; it was not written by `phev-marl train`.")
    cfg = OmegaConf.load(cfg_file)
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    return cfg, state


LEGACY_ENV_DEFAULTS: dict[str, float] = {"mg1_start_threshold": 0.02, "mg1_min_load": 0.0, "beta_high": 0.0}
"""The env options a run saved before they existed was trained with (the plain MG1 load fraction and
the paper's eq. 23); ``load_controller`` fills them in, so old runs evaluate as they were trained."""

POLICIES: tuple[str, ...] = ("best", "last")
"""Which policy of a run: ``best`` (the best-validated one, what the trainer keeps) or ``last``."""


def load_controller(run_dir: str | Path, agent: str | None = None, policy: str = "best") -> PolicyController:
    """The deterministic policy of a trained run as a ``simulate`` controller (no exploration noise).

    Args:
        run_dir: a ``phev-marl train`` run directory (holds ``config.yaml`` and ``checkpoints/last.pt``).
        agent: ``None`` for the whole learned system; for a multi-agent run ``"mg1"`` or ``"mg2"``
            keeps only that agent's actor (see :class:`PolicyController`).
        policy: ``"best"`` (default: the best-validated policy, see docs/training.md) or ``"last"``.
            Runs saved before the best policy was kept have only the last one.

    Raises:
        ValueError: naming ``run_dir`` if it does not exist or holds no checkpoint or config.

    Example:
        >>> from phev_marl.sim import simulate
        >>> ctrl = load_controller("outputs/train/2026-01-01_00-00-00")  # doctest: +SKIP
        >>> simulate(ctrl, "udds", 0.28).summary["soc_error_pct"] < 5  # doctest: +SKIP
        True
    """
    from phev_marl.train.config import TrainConfig
    from phev_marl.train.learners import build_learner
    from omegaconf import OmegaConf

    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {list(POLICIES)}, got {policy!r}.")
    cfg, state = _load_run(run_dir)
    for key, value in LEGACY_ENV_DEFAULTS.items():  # runs saved before these options existed
        if key not in cfg.env:
            cfg.env[key] = value
    cfg = OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg)
    learner = build_learner(cfg)
    learner.load_state_dict(state["learner"])
    learner.env.close()
    best = state.get("best")
    actor_state = best["actor"] if policy == "best" and best is not None else None
    return controller_from_learner(learner, agent=agent, actor_state=actor_state)


def controller_from_learner(learner: Any, agent: str | None = None,
                            actor_state: dict[str, torch.Tensor] | None = None) -> PolicyController:
    """A :class:`PolicyController` over a learner's current (deterministic) actor, or over the actor
    weights ``actor_state`` (a ``state_dict`` of ``learner.actor_net``, e.g. the best-validated one)."""
    low, high = learner.action_bounds
    if actor_state is None:
        nets = learner.actor_copies()
    else:
        import copy

        saved = copy.deepcopy(learner.actor_net.state_dict())
        learner.actor_net.load_state_dict(actor_state)
        nets = learner.actor_copies()
        learner.actor_net.load_state_dict(saved)
    return PolicyController(nets, learner.system, learner.observation_features, low, high,
                            agent=agent, soc_ref=learner.soc_ref, mg1_start_threshold=learner.mg1_map[0],
                            mg1_min_load=learner.mg1_map[1])


def evaluate_run(run_dir: str | Path, cycles: Sequence[str], initial_soc: float | None = None,
                 agent: str | None = None, policy: str = "best") -> dict[str, dict[str, float]]:
    """Drive each cycle with a run's deterministic policy; the summary metrics per cycle.

    Args:
        run_dir: the run directory.
        cycles: cycle names.
        initial_soc: the initial SoC; the run's ``trainer.eval_initial_soc`` / ``env.initial_soc`` if None.
        agent, policy: as :func:`load_controller`.
    """
    from phev_marl.sim import simulate
    from phev_marl.sim.core import Simulator
    from phev_marl.sim.vehicle import load_vehicle

    cfg, _ = _load_run(run_dir)
    ctrl = load_controller(run_dir, agent=agent, policy=policy)
    soc0 = initial_soc
    if soc0 is None:
        soc0 = cfg.trainer.eval_initial_soc if cfg.trainer.get("eval_initial_soc") is not None else cfg.env.initial_soc
    sim = Simulator(load_vehicle(str(cfg.vehicle.name)))
    out: dict[str, dict[str, float]] = {}
    for name in cycles:
        res = simulate(ctrl, name, float(soc0), simulator=sim)
        out[name] = summary_of(res.summary)
    return out
