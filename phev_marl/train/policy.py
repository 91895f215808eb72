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
from omegaconf import OmegaConf

from phev_marl._io import RunFileError
from phev_marl.control.learned import LearnedController
from phev_marl.control.numpy_actor import NumpyActor
from phev_marl.envs.gym_envs import MultiModePHEVSingleEnv
from phev_marl.envs.options import EnvOptions
from phev_marl.sim.core import Simulator
from phev_marl.sim.simulate import simulate
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.config import default_config
from phev_marl.train.integrity import check_integrity, non_finite_tensors
from phev_marl.train.learners import build_learner
from phev_marl.train.nets import mlp_layers
from phev_marl.train.rundir import check_run_dir, checkpoint_path  # checkpoint_path: re-exported

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "CheckpointError", "PolicyController", "SUMMARY_KEYS",
           "checkpoint_path", "evaluate_run", "load_controller", "read_checkpoint", "summary_of"]

SUMMARY_KEYS: tuple[str, ...] = ("fuel_l_per_100km", "fuel_corrected_l_per_100km", "fuel_total_l_per_100km",
                                 "fuel_total_corrected_l_per_100km", "engine_starts_per_km", "soc_end", "soc_error_pct")
"""The evaluation metrics recorded per cycle (``metrics.json`` ``eval``): the map's fuel (what the env's
reward and info see), the fuel with the engine starts' fuel (``fuel_total_*``, what ``compare`` ranks
on; docs/metrics.md), both also SoC-corrected, starts per km and the SoC."""



def _single_env_mg2_command() -> float:
    """MG2's fixed command in ``MultiModePHEV-Single-v0`` (read from the env, not restated here)."""
    return float(inspect.signature(MultiModePHEVSingleEnv).parameters["u_mg2_constant"].default)


class PolicyController(LearnedController):
    """A deterministic learned policy as a simulator controller ``(ControllerInput) -> (u_mg1, u_mg2)``.

    The actor's trained weights (per-agent MLPs, see
    :meth:`~phev_marl.train.learners.Learner.actor_copies`) run in numpy, through the exported
    policy's :class:`~phev_marl.control.exported.NumpyActor`: ``TanhDelta``'s deterministic output
    ``low + (high - low) * (tanh(x) + 1) / 2`` of the same MLPs, in float32, so validation, evaluation
    and a ``phev-marl export format=numpy`` file take the same decisions. A decision costs about 13 us
    of CPU time against about 100 us for torch's forward of the same MLPs (``benchmarks/bench_policy.py``);
    tests check it against the TorchRL policy. The observation, the commands and the fixed rules are those
    of every learned controller (:class:`phev_marl.control.exported.LearnedController`, shared with the
    exported policies). ``actor_nets`` stays the source of the TorchScript and ONNX exports.

    Args:
        actor_nets: one plain MLP (``Linear`` and one activation) per agent (``multi``: mg1, mg2) or
            one (``single``, ``joint``).
        system: ``multi`` (two agents), ``single`` (u_mg1; MG2 by the env's rule) or ``joint``.
        options: the env options the policy was trained with (:class:`~phev_marl.envs.options.EnvOptions`:
            the observation, the target, the driving rules; its ``charge_ceiling`` supervises at drive time).
        low, high: action bounds, broadcastable to each net's output.
        agent: ``None`` (every learned output) or, for ``multi``, ``"mg1"`` / ``"mg2"``: use that
            agent's actor only; the other machine follows a fixed rule (MG2: the single-agent env's
            constant command; MG1: 0, no generation).
        soc_ref_shift: the target relative to each drive's initial SoC (the kept policy's calibration,
            ``trainer.validation_ref_shifts``; 0 = the env's target), one value or one per vehicle.

    Raises:
        ValueError: a net is not such an MLP, or the agents' nets differ in depth or activation.

    Example:
        >>> ctrl = controller_from_learner(learner)  # doctest: +SKIP
        >>> simulate(ctrl, "udds", 0.28).summary["soc_end"]  # doctest: +SKIP
    """

    def __init__(self, actor_nets: Sequence[torch.nn.Module], system: str, options: EnvOptions,
                 low: torch.Tensor, high: torch.Tensor, agent: str | None = None,
                 soc_ref_shift: float | np.ndarray = 0.0) -> None:
        super().__init__(system, options, mg2_rule=_single_env_mg2_command(), agent=agent, soc_ref_shift=soc_ref_shift)
        expected = 2 if system == "multi" else 1
        if len(actor_nets) != expected:
            raise ValueError(f"a {system!r} policy needs {expected} actor net(s), got {len(actor_nets)}.")
        self.actor_nets = list(actor_nets)
        self._low = low.detach().float()
        self._high = high.detach().float()
        nets = [mlp_layers(n) for n in self.actor_nets]
        acts = {(a, p) for _, a, p in nets}
        if len(acts) > 1:
            raise ValueError(f"the agents' actors use different activations {sorted(acts)}.")
        self.activation, self.activation_param = acts.pop()
        self.layers = [layers for layers, _, _ in nets]  # per net, (W (in, out), b) float32: what export writes
        cols = 1 if system == "single" else 2
        low_np, high_np = (np.broadcast_to(b.reshape(-1).numpy(), (cols,)) if b.numel() == 1 else
                           b.reshape(-1)[:cols].numpy() for b in (self._low, self._high))
        self._actor = NumpyActor(self.layers, self.activation, self.activation_param, system, low_np, high_np,
                                 self._mg2_rule)

    def actions(self, x: np.ndarray) -> np.ndarray:
        """Deterministic actions for observations ``x`` (N, features): (N, 2) as [u_mg1, u_mg2]."""
        if self.system == "multi" and self.agent_specific:
            # Each agent's own observation: they differ in the agent features (agent_id, own_prev_action).
            a = self._actor.per_agent([x, self.agent_observation(x, 1)])
        else:
            a = self._actor(x)
        return self._fixed_rules(a)


def summary_of(summary: dict[str, Any]) -> dict[str, float]:
    """The evaluation metrics (:data:`SUMMARY_KEYS`) of a ``simulate`` summary."""
    return {k: float(summary[k]) for k in SUMMARY_KEYS}


CHECKPOINT_FORMAT = "phev-marl/checkpoint"
"""The ``format`` entry of every checkpoint this package writes."""
CHECKPOINT_VERSION = 2
"""The checkpoint layout's version (2: format, version and system inside; plain types and tensors only,
loadable with ``torch.load(weights_only=True)``). Version 1 (no ``format`` entry) is not read."""


class CheckpointError(RunFileError):
    """A checkpoint cannot be used: missing, truncated, foreign, from another format version, altered
    after it was written (its content hash), with non-finite weights, or not matching the run's
    config; the message names the file."""


def read_checkpoint(path: str | Path, system: str | None = None) -> dict[str, Any]:
    """Load a checkpoint safely and check that it is one of ours.

    Loads with ``torch.load(..., weights_only=True)``: only tensors and plain Python types are
    unpickled, so a checkpoint from someone else cannot run code on load.

    Args:
        path: the checkpoint file (``<run>/checkpoints/last.pt``).
        system: if given, the ``agent.system`` the checkpoint must hold.

    Raises:
        CheckpointError: naming ``path``: missing, unreadable or truncated, unsafe (objects other than
            tensors and plain types), foreign (no phev-marl format entry), another format version,
            altered after it was written (its content hash, :mod:`phev_marl.train.integrity`; a file
            without one is read with a warning), non-finite weights, or another system.
    """
    import pickle

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist.")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(f"checkpoint {str(path)!r} holds objects other than tensors and plain Python types, "
                              f"so it was not loaded (it could run code): {str(exc).splitlines()[0]}. Only load "
                              "checkpoints written by phev-marl.") from None
    except (EOFError, RuntimeError, OSError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise CheckpointError(f"checkpoint {str(path)!r} is unreadable or truncated ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else 'no detail'}); restore it or retrain.") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"checkpoint {str(path)!r} was not written by phev-marl (no format entry "
                              f"{CHECKPOINT_FORMAT!r}); pass the checkpoint of a `phev-marl train` run.")
    version = state.get("version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {version!r}; this phev-marl reads version "
                              f"{CHECKPOINT_VERSION}. Retrain with this version.")
    try:
        check_integrity(state, str(path))
    except ValueError as exc:
        raise CheckpointError(str(exc)) from None
    missing = [k for k in ("system", "learner", "episode") if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r} lacks {missing}; it is damaged. Restore it or retrain.")
    if not isinstance(state["learner"], dict) or not isinstance(state["learner"].get("loss"), dict):
        raise CheckpointError(f"checkpoint {str(path)!r} lacks the networks (learner.loss); it is damaged. Restore it "
                              "or retrain.")
    bad = non_finite_tensors({"learner": state["learner"], "best": state.get("best")})
    if bad:
        raise CheckpointError(f"checkpoint {str(path)!r} holds non-finite (NaN or inf) weights in {bad[:3]}"
                              f"{' ...' if len(bad) > 3 else ''}; it cannot be evaluated, exported or resumed. Use an "
                              "earlier checkpoint or retrain.")
    if system is not None and state["system"] != system:
        raise CheckpointError(f"checkpoint {str(path)!r} holds an agent.system={state['system']} run, not {system}.")
    return state


def _load_run(run_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    # The files are checked by the one run-dir check; whether the run finished is the caller's question
    # (evaluate and compare ask it up front, see phev_marl.train.rundir.check_run_dir).
    info = check_run_dir(run_dir, allow_unfinished=True)
    cfg = OmegaConf.load(info.path / "config.yaml")  # checked by check_run_dir (safe YAML, a run's config)
    state = read_checkpoint(info.checkpoint, system=str(cfg.agent.system))
    return cfg, state


def load_learner_state(learner: Any, state: dict[str, Any], source: str | Path) -> None:
    """``learner.load_state_dict(state["learner"])``; CheckpointError naming ``source`` when the
    checkpoint's networks do not fit the learner its config builds (missing or misshapen entries)."""
    try:
        learner.load_state_dict(state["learner"])
    except (KeyError, RuntimeError, ValueError, TypeError, AttributeError, IndexError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise CheckpointError(f"checkpoint {str(source)!r} does not fit the networks of its run's config "
                              f"({type(exc).__name__}: {detail[:200]}); it is damaged. Restore it or retrain.") from None


POLICIES: tuple[str, ...] = ("best", "last")
"""Which policy of a run: ``best`` (the best-validated one, what the trainer keeps) or ``last``."""


def load_controller(run_dir: str | Path, agent: str | None = None, policy: str = "best") -> PolicyController:
    """The deterministic policy of a trained run as a ``simulate`` controller (no exploration noise).

    Args:
        run_dir: a ``phev-marl train`` run directory (holds ``config.yaml`` and ``checkpoints/last.pt``).
        agent: ``None`` for the whole learned system; for a multi-agent run ``"mg1"`` or ``"mg2"``
            keeps only that agent's actor (see :class:`PolicyController`).
        policy: ``"best"`` (default: the best-validated policy, see docs/training.md, with the target
            calibrated on validation, ``trainer.validation_ref_shifts``) or ``"last"`` (the env's target).
            Runs saved before the best policy was kept have only the last one.

    Raises:
        ValueError: naming ``run_dir`` if it does not exist or holds no checkpoint or config.

    Example:
        >>> from phev_marl.sim import simulate
        >>> ctrl = load_controller("outputs/train/2026-01-01_00-00-00")  # doctest: +SKIP
        >>> simulate(ctrl, "udds", 0.28).summary["soc_error_pct"] < 5  # doctest: +SKIP
        True
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {list(POLICIES)}, got {policy!r}.")
    cfg, state = _load_run(run_dir)
    # The env options through the one rule for older files (an option the run lacks takes the value
    # that reproduces its behaviour: EnvOptions.from_dict); other keys added since take today's defaults.
    env = {**EnvOptions.from_dict(cfg.env, str(run_dir)).to_dict(), **{k: cfg.env[k] for k in ("backend", "num_envs")
                                                                      if k in cfg.env}}
    cfg = OmegaConf.merge(default_config(), cfg, {"env": env})
    learner = build_learner(cfg)
    load_learner_state(learner, state, checkpoint_path(run_dir))
    learner.env.close()
    best = state.get("best")
    kept = policy == "best" and best is not None
    actor_state = best["actor"] if kept else None
    if kept and not isinstance(actor_state, dict):
        raise CheckpointError(f"checkpoint {str(checkpoint_path(run_dir))!r}: its kept policy (best.actor) is damaged; "
                              "evaluate policy=last or restore the file.")
    # the kept policy's calibrated target (trainer.validation_ref_shifts; 0 for runs saved before it and for "last")
    shift = float(best.get("ref_shift", 0.0)) if kept else 0.0
    return controller_from_learner(learner, agent=agent, actor_state=actor_state, soc_ref_shift=shift)


def controller_from_learner(learner: Any, agent: str | None = None,
                            actor_state: dict[str, torch.Tensor] | None = None,
                            soc_ref_shift: float | np.ndarray = 0.0) -> PolicyController:
    """A :class:`PolicyController` over a learner's current (deterministic) actor, or over the actor
    weights ``actor_state`` (a ``state_dict`` of ``learner.actor_net``, e.g. the best-validated one),
    tracking a target ``soc_ref_shift`` off each drive's initial SoC (the kept policy's calibration)."""
    low, high = learner.action_bounds
    if actor_state is None:
        nets = learner.actor_copies()
    else:
        import copy

        saved = copy.deepcopy(learner.actor_net.state_dict())
        learner.actor_net.load_state_dict(actor_state)
        nets = learner.actor_copies()
        learner.actor_net.load_state_dict(saved)
    return PolicyController(nets, learner.system, learner.env_options, low, high, agent=agent,
                            soc_ref_shift=soc_ref_shift)


def evaluate_run(run_dir: str | Path, cycles: Sequence[str], initial_soc: float | None = None,
                 agent: str | None = None, policy: str = "best", vehicle: str | None = None) -> dict[str, dict[str, float]]:
    """Drive each cycle with a run's deterministic policy; the summary metrics per cycle.

    Args:
        run_dir: the run directory.
        cycles: cycle names.
        initial_soc: the initial SoC; the run's ``trainer.eval_initial_soc`` / ``env.initial_soc`` if None.
        agent, policy: as :func:`load_controller`.
        vehicle: drive this vehicle (a shipped name or a TOML path) instead of the run's own.
    """
    cfg, _ = _load_run(run_dir)
    ctrl = load_controller(run_dir, agent=agent, policy=policy)
    soc0 = initial_soc
    if soc0 is None:
        soc0 = cfg.trainer.eval_initial_soc if cfg.trainer.get("eval_initial_soc") is not None else cfg.env.initial_soc
    sim = Simulator(load_vehicle(str(cfg.vehicle.name) if vehicle is None else vehicle))
    out: dict[str, dict[str, float]] = {}
    for name in cycles:
        res = simulate(ctrl, name, float(soc0), simulator=sim)
        out[name] = summary_of(res.summary)
    return out
