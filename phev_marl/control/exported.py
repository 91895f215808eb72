"""Learned policies as ``simulate`` controllers: the shared observation plumbing, and exported policies
that run without torch.

:class:`LearnedController` is what every learned controller shares: it builds each observation with
the environment's own :class:`~phev_marl.envs.observation.ObservationLayout` (the features and
scaling the agents saw in training), turns the actions into the simulator's commands and keeps the
last applied actions for the ``prev_actions`` feature. :class:`phev_marl.train.policy.PolicyController`
(the torch actor of a run directory) and :class:`ExportedPolicy` (a file written by ``phev-marl
export``) only add how the actions are computed from an observation.

:class:`ExportedPolicy` runs an exported file in one of three formats:

* ``numpy`` (``.npz``, loadable with ``allow_pickle=False``): the actor weights and the observation
  layout; runs with numpy alone (no torch import). Both agents' MLPs are fused into one MLP with
  block-diagonal weights, so a decision is one matrix product per layer, into preallocated float32
  buffers.
* ``onnx`` (``.onnx``, needs ``onnxruntime``) and ``torchscript`` (``.pt``, needs ``torch``): the same
  computation as a graph, observation ``(N, features)`` float32 -> action ``(N, 2)`` float32.

Every format maps an observation to the env's actions ``[u_mg1, u_mg2]`` in [-1, 1] (MG2's fixed
command already filled in for a ``single`` policy) and carries the same metadata (a JSON object:
system, observation features and their scaling, action bounds, the SoC target); docs/deployment.md
describes it.

Example:
    >>> from phev_marl.control import ExportedPolicy
    >>> from phev_marl.sim import simulate
    >>> policy = ExportedPolicy.load("policy.npz")  # doctest: +SKIP
    >>> simulate(policy, "wltc", 0.28).summary["fuel_corrected_l_per_100km"]  # doctest: +SKIP
    4.2
"""

from __future__ import annotations

import abc
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from phev_marl.control.base import BaseController
from phev_marl.envs.core import (MG1_ON_THRESHOLD, charge_guard, check_charge_ceiling, engine_hold, sim_commands,
                                 track_engine)
from phev_marl.envs.observation import (
    ACCEL_REF_MPS2,
    AGENT_FEATURES,
    OBSERVATION_FEATURES,
    SOC_OBS_SCALE,
    ObservationLayout,
    resolve_observation,
)
from phev_marl.sim.params import Vehicle
from phev_marl.sim.simulate import ControllerInput

__all__ = ["ACTIVATIONS", "EXPORT_FORMATS", "EXPORT_FORMAT_VERSION", "EXPORT_SUFFIXES", "SYSTEMS",
           "ExportedPolicy", "LearnedController", "NumpyActor", "format_of"]

SYSTEMS: tuple[str, ...] = ("multi", "single", "joint")
"""The learned systems: two agents (mg1, mg2), one agent for MG1 (MG2 by a fixed rule), one joint agent."""

EXPORT_FORMATS: tuple[str, ...] = ("numpy", "onnx", "torchscript")
EXPORT_SUFFIXES: dict[str, str] = {"numpy": ".npz", "onnx": ".onnx", "torchscript": ".pt"}
"""The file suffix of each export format (how :meth:`ExportedPolicy.load` tells them apart)."""
EXPORT_FORMAT_VERSION = 2
"""Version of the exported files' layout and metadata (raised when either changes)."""
METADATA_KEY = "phev_marl"
"""Name of the metadata entry: an ``.npz`` array, an ONNX ``metadata_props`` key, a TorchScript extra file
(``phev_marl.json``)."""

ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "elu", "leaky_relu")
"""Hidden-layer activations an exported MLP may use (``agent.activation``)."""


def format_of(path: str | Path) -> str:
    """The export format of a file name, by its suffix (:data:`EXPORT_SUFFIXES`); ValueError otherwise."""
    suffix = Path(path).suffix.lower()
    for fmt, suf in EXPORT_SUFFIXES.items():
        if suffix == suf:
            return fmt
    raise ValueError(f"cannot tell the export format of {str(path)!r} from its suffix {suffix!r}; expected one of "
                     f"{', '.join(f'{s} ({f})' for f, s in EXPORT_SUFFIXES.items())}.")


class LearnedController(BaseController):
    """A learned deterministic policy as a simulator controller ``(ControllerInput) -> (u_mg1, u_mg2)``.

    Subclasses implement :meth:`actions` (observations ``(N, features)`` -> env actions ``(N, 2)``).

    Args:
        system: ``multi``, ``single`` or ``joint``.
        observation: the observation features the policy was trained on.
        soc_ref: the env's fixed SoC target, or None (each drive's initial SoC, the env's default).
        mg2_rule: MG2's fixed command of the single-agent env (used for ``single`` and ``agent="mg1"``).
        mg1_start_threshold, mg1_min_load, mg1_min_on_s: the env's MG1 action mapping
            (:func:`~phev_marl.envs.core.sim_commands`).
        braking_soc: the env's option of that name: the ``soc`` feature adds the SoC an electric
            stop from the current speed would return.
        charge_ceiling: the env's option of that name (:func:`~phev_marl.envs.core.charge_guard`): no
            engine charging while the SoC plus a stop's return is this far above the target; None = off.
        soc_ref_shift: where the target sits relative to each drive's initial SoC (negative: below),
            1; one value, or one per vehicle of a batched drive. 0 (default) is the env's target. The
            trainer calibrates it on the validation cases (``trainer.validation_ref_shifts``); it
            needs ``soc_ref=None``.
        agent: ``None`` (every learned output) or, for ``multi``, ``"mg1"`` / ``"mg2"``: keep that
            agent's output only; the other machine follows a fixed rule (MG2: ``mg2_rule``; MG1: idle).
    """

    name = "learned"

    def __init__(self, system: str, observation: Sequence[str], soc_ref: float | None = None,
                 mg2_rule: float = 0.0, agent: str | None = None, mg1_start_threshold: float = MG1_ON_THRESHOLD,
                 mg1_min_load: float = 0.0, mg1_min_on_s: int = 0, braking_soc: bool = False,
                 soc_ref_shift: float | np.ndarray = 0.0, charge_ceiling: float | None = None) -> None:
        super().__init__()
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {list(SYSTEMS)}, got {system!r}.")
        if agent is not None and (system != "multi" or agent not in ("mg1", "mg2")):
            raise ValueError(f"agent must be None, or 'mg1' / 'mg2' for a multi-agent run; got agent={agent!r} "
                             f"for a {system!r} run.")
        self.system = system
        self.observation = resolve_observation(observation)
        # The agents' observations differ only in the agent features (agent_id, own_prev_action).
        self.agent_specific = any(name in AGENT_FEATURES for name in self.observation)
        self.soc_ref = soc_ref
        shift = np.asarray(soc_ref_shift, dtype=float)
        if not np.all(np.isfinite(shift)) or np.any(np.abs(shift) > 0.1) or shift.ndim > 1:
            raise ValueError(f"soc_ref_shift must be a number or a 1-D array within [-0.1, 0.1], got {soc_ref_shift!r}.")
        if soc_ref is not None and np.any(shift != 0.0):
            raise ValueError(f"soc_ref_shift={soc_ref_shift!r} moves the target off each drive's initial SoC, but "
                             f"soc_ref={soc_ref} fixes it; set one of them.")
        self.soc_ref_shift = float(shift) if shift.ndim == 0 else shift
        self.agent = agent
        self._mg2_rule = float(mg2_rule)
        # The env's MG1 action mapping (engine on/off hysteresis and minimum load, sim_commands).
        self.mg1_start_threshold = float(mg1_start_threshold)
        self.mg1_min_load = float(mg1_min_load)
        self.mg1_min_on_s = int(mg1_min_on_s)
        self.braking_soc = bool(braking_soc)  # the env's soc feature adds the SoC a stop would return
        self.charge_ceiling = check_charge_ceiling(charge_ceiling)  # a caller's argument or a file's metadata
        self._layout: ObservationLayout | None = None
        self._prev = np.zeros((0, 2))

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
        """Prepare the observation builder for ``vehicle`` (called by ``simulate``)."""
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
        self._engine_on = np.zeros(n, dtype=bool)
        self._run_s = np.zeros(n, dtype=np.int64)
        self._blocked = np.zeros(n, dtype=bool)  # at the charge ceiling (charge_guard's state)
        self._ceiling = (np.zeros(n), np.zeros(n))  # seen SoC, ceiling

    def _observe_into(self, obs: ControllerInput) -> np.ndarray:
        if obs.step == 0:
            # The env's default target: each episode's initial SoC (a fixed env.soc_ref overrides it).
            if self.soc_ref is None:  # calibrated: soc_ref_shift off the initial SoC (0: the env's target)
                np.add(obs.soc, self.soc_ref_shift, out=self._soc_ref)
            else:
                self._soc_ref[:] = self.soc_ref
        out = self._obs
        self._layout.cycle_features(out, obs.t_dem_nm, obs.speed_mps, obs.accel_mps2, obs.step, self._n_steps)
        if obs.last is None or obs.step == 0:
            self._engine_on[:] = False
            self._run_s[:] = 0
            self._blocked[:] = False
        else:  # the engine ran in the last step (the env's engine_on feature), for _run_s steps
            track_engine(obs.last.mode >= 1, self._engine_on, self._run_s)
        soc = obs.soc
        if self.braking_soc:
            soc = np.add(obs.soc, self._braking[obs.step], out=self._soc_seen)
        self._layout.state_features(out, soc, self._soc_ref, self._prev, self._engine_on)
        return out

    def observe(self, obs: ControllerInput) -> np.ndarray:
        """The (N, features) observations the env would show mg1 (and the single and joint actors) before
        step ``obs.step`` (a copy); :meth:`agent_observation` gives mg2's."""
        return self._observe_into(obs).copy()

    def agent_observation(self, x: np.ndarray, agent: int) -> np.ndarray:
        """Agent ``agent``'s (0: mg1, 1: mg2) observations from mg1's ``x`` (N, features), as the env shows them."""
        out = x.copy()
        self._layout.agent_features(out, agent, self._prev)
        return out

    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        if self._layout is None or self._prev.shape[0] != obs.soc.size:
            raise ValueError(f"{type(self).__name__}.reset(n, cycle, vehicle) must be called before the first step "
                             "(phev_marl.sim.simulate does this).")
        u = self.actions(self._observe_into(obs))
        self._prev[:] = u
        # the env's MG1 mapping, with the engine state the env keeps (set by the observation)
        self._u1[:], self._u2[:] = sim_commands(u[:, 0], u[:, 1], self._engine_on, self.mg1_start_threshold,
                                                self.mg1_min_load,
                                                engine_hold(self._engine_on, self._run_s, self.mg1_min_on_s))
        if self.charge_ceiling is not None:  # the env's ceiling, with the state it keeps
            seen, ceiling = self._ceiling
            if not self.braking_soc:  # with braking_soc the observation computed it already (_soc_seen)
                np.add(obs.soc, self._braking[obs.step], out=seen)
            else:
                seen = self._soc_seen
            np.add(self._soc_ref, self.charge_ceiling, out=ceiling)
            charge_guard(self._u1, self._u2, seen, ceiling, self._blocked)
        return self._u1, self._u2

    def __repr__(self) -> str:
        return f"{type(self).__name__}(system={self.system!r}, agent={self.agent!r})"


# -- the numpy actor -------------------------------------------------------------------------------


def _activation(name: str, param: float) -> Callable[[np.ndarray, np.ndarray], None]:
    """In-place activation ``h <- act(h)`` (``tmp``: a scratch buffer of ``h``'s shape), as torch computes it."""
    if name == "relu":
        return lambda h, tmp: np.maximum(h, 0.0, out=h)
    if name == "tanh":
        return lambda h, tmp: np.tanh(h, out=h)
    if name == "leaky_relu":  # max(h, slope * h) for 0 <= slope <= 1
        slope = np.float32(param)

        def leaky(h: np.ndarray, tmp: np.ndarray) -> None:
            np.multiply(h, slope, out=tmp)
            np.maximum(h, tmp, out=h)

        return leaky
    if name == "elu":  # h if h > 0 else alpha * expm1(h)
        alpha = np.float32(param)

        def elu(h: np.ndarray, tmp: np.ndarray) -> None:
            np.minimum(h, 0.0, out=tmp)
            np.expm1(tmp, out=tmp)
            tmp *= alpha
            np.maximum(h, 0.0, out=h)
            h += tmp

        return elu
    raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {name!r}.")


class NumpyActor:
    """The exported actor in numpy: observation ``(N, F)`` float32 -> env actions ``(N, 2)`` float64.

    Both agents' MLPs of a ``multi`` policy are fused into one: the first layers side by side (both
    agents see the same observation), the later ones block-diagonal, the last one with one output
    column per agent. A zero block adds exact zeros, so the fused product equals the per-agent ones to
    float32 round-off (the order of the sums may differ). With ``relu``, ``leaky_relu`` or ``elu``
    (activations that map 1 to 1) the biases are folded into the weights: the input gets a constant
    column of ones and every hidden layer one more unit that carries it, so a layer is one
    ``np.dot`` and one activation. Buffers are allocated once per batch size; a decision for one
    vehicle is about ten numpy calls (benchmarks/bench_policy.py).

    Args:
        weights: per net, the list of ``(W (in, out), b (out,))`` float32 layers.
        activation, activation_param: the hidden activation (:data:`ACTIVATIONS`) and its parameter
            (``leaky_relu``'s slope, ``elu``'s alpha; ignored otherwise).
        system: ``multi`` (two nets, one output each), ``single`` (one net, output u_mg1) or ``joint``
            (one net, outputs [u_mg1, u_mg2]).
        low, high: the action bounds, one per action the nets give (2, or 1 for ``single``).
        mg2_rule: MG2's fixed command for ``single``.
    """

    def __init__(self, weights: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]], activation: str,
                 activation_param: float, system: str, low: np.ndarray, high: np.ndarray, mg2_rule: float) -> None:
        nets = [[(np.asarray(w, np.float32), np.asarray(b, np.float32).reshape(-1)) for w, b in net] for net in weights]
        expected = 2 if system == "multi" else 1
        if len(nets) != expected:
            raise ValueError(f"a {system!r} policy needs {expected} actor net(s), got {len(nets)}.")
        depth = {len(net) for net in nets}
        if len(depth) != 1:
            raise ValueError(f"the agents' actor nets have different depths {sorted(depth)}; export cannot fuse them.")
        for net in nets:
            for w, b in net:
                if w.ndim != 2 or b.shape != (w.shape[1],):
                    raise ValueError(f"a layer needs W (in, out) and b (out,), got {w.shape} and {b.shape}.")
        self._act = _activation(activation, activation_param)
        if activation == "leaky_relu" and not 0.0 <= activation_param <= 1.0:
            raise ValueError(f"leaky_relu's slope must be in [0, 1], got {activation_param}.")
        self.system = system
        cols = 1 if system == "single" else 2
        layers = [self._fuse([net[i] for net in nets], first=i == 0) for i in range(depth.pop())]
        if system == "multi" and layers[-1][0].shape[1] != 2:
            raise ValueError(f"each agent's actor must give one action, got {layers[-1][0].shape[1] // 2}.")
        w_last, b_last = layers[-1]
        if w_last.shape[1] < cols:
            raise ValueError(f"a {system!r} actor needs at least {cols} output(s), got {w_last.shape[1]}.")
        layers[-1] = (np.ascontiguousarray(w_last[:, :cols]), np.ascontiguousarray(b_last[:cols]))
        self.n_features = int(layers[0][0].shape[0])
        self._cols = cols
        low = np.asarray(low, np.float32).reshape(-1)
        high = np.asarray(high, np.float32).reshape(-1)
        if low.size != cols or high.size != cols:
            raise ValueError(f"action bounds need {cols} entries, got low {low.size}, high {high.size}.")
        self._low, self._high = low, high
        # With bounds [-1, 1], TanhDelta's value low + (high - low) * (tanh(z) + 1) / 2 is tanh(z) to
        # round-off, inside [-1, 1]: no scaling and no clip.
        self._identity = bool(np.all(low == -1.0) and np.all(high == 1.0))
        self.mg2_rule = float(np.clip(mg2_rule, -1.0, 1.0))
        self._fold = activation in ("relu", "leaky_relu", "elu")
        self._relu = activation == "relu"
        prep = self._folded if self._fold else (lambda ls: ls)
        self.layers = prep(layers)  # both agents fused (one product per layer)
        # Per agent (multi): for large batches, where the fused layers' zero blocks would double the flops.
        self._agent_layers = [prep(list(net)) for net in nets] if system == "multi" else []
        self._n = -1
        self._pa_n = -1  # per_agent's batch size

    @staticmethod
    def _fuse(layers: list[tuple[np.ndarray, np.ndarray]], first: bool) -> tuple[np.ndarray, np.ndarray]:
        if len(layers) == 1:
            return layers[0]
        if first:  # every agent sees the same observation: the layers side by side
            w = np.concatenate([w for w, _ in layers], axis=1)
        else:
            w = np.zeros((sum(x.shape[0] for x, _ in layers), sum(x.shape[1] for x, _ in layers)), np.float32)
            r = c = 0
            for wi, _ in layers:
                w[r:r + wi.shape[0], c:c + wi.shape[1]] = wi
                r, c = r + wi.shape[0], c + wi.shape[1]
        return w, np.concatenate([b for _, b in layers])

    @staticmethod
    def _folded(layers: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, None]]:
        """``[W; b]`` with a last input row of ones; hidden layers get one more unit that stays 1."""
        out: list[tuple[np.ndarray, None]] = []
        last = len(layers) - 1
        for i, (w, b) in enumerate(layers):
            extra = 0 if i == last else 1
            wa = np.zeros((w.shape[0] + 1, w.shape[1] + extra), np.float32)
            wa[:-1, :w.shape[1]] = w
            wa[-1, :w.shape[1]] = b
            if extra:
                wa[-1, -1] = 1.0  # the constant unit: act(1) = 1
            out.append((wa, None))
        return out

    SPLIT_BATCH = 64
    """From this batch size on, a ``multi`` policy runs each agent's MLP on its own (fewer flops)."""

    def _plan(self, layers: list[tuple[np.ndarray, np.ndarray | None]], n: int) -> list[tuple[Any, ...]]:
        last = len(layers) - 1
        return [(w, b, np.empty((n, w.shape[1]), np.float32), np.empty((n, w.shape[1]), np.float32), i < last)
                for i, (w, b) in enumerate(layers)]

    def _buffers(self, n: int) -> None:
        self._x = np.ones((n, self.n_features + 1), np.float32)  # with the constant column (folded biases)
        if self._agent_layers and n >= self.SPLIT_BATCH:
            self._plans = [self._plan(net, n) for net in self._agent_layers]
        else:
            self._plans = [self._plan(self.layers, n)]
        self._z2 = np.empty((n, 2), np.float32)
        self._n = n

    def _run(self, plan: list[tuple[Any, ...]], h_in: np.ndarray) -> np.ndarray:
        relu, act = self._relu, self._act
        for w, b, h, tmp, hidden in plan:
            np.dot(h_in, w, out=h)
            if b is not None:
                h += b
            if hidden:
                if relu:
                    np.maximum(h, 0.0, out=h)
                else:
                    act(h, tmp)
            h_in = h
        return h_in

    def per_agent(self, xs: Sequence[np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
        """Env actions ``(N, 2)`` of a ``multi`` policy whose agents see different observations
        (``xs[i]``: agent ``i``'s ``(N, F)``, e.g. with ``agent_id`` observed): each agent's own MLP."""
        if self.system != "multi" or len(xs) != 2:
            raise ValueError(f"per_agent needs a 'multi' policy and two observations, got {self.system!r} and {len(xs)}.")
        n = xs[0].shape[0]
        if out is None:
            out = np.empty((n, 2))
        if self._pa_n != n:  # buffers once per batch size: per agent, its input and its layers' outputs
            self._pa_n = n
            self._pa = [(np.ones((n, self.n_features + 1), np.float32), self._plan(net, n)) for net in self._agent_layers]
            self._pa_z = np.empty((n, 2), np.float32)
        z = self._pa_z
        for i, (x, (buf, plan)) in enumerate(zip(xs, self._pa)):
            if x.ndim != 2 or x.shape != (n, self.n_features):
                raise ValueError(f"observations must have shape ({n}, {self.n_features}), got {x.shape}.")
            if self._fold:
                buf[:, :-1] = x
                h_in = buf
            else:
                h_in = x if x.dtype == np.float32 else x.astype(np.float32)
            z[:, i] = self._run(plan, h_in)[:, 0]
        return self._squash(z, out)

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Env actions ``(N, 2)`` (float64, written into ``out`` when given) for observations ``x`` (N, F)."""
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ValueError(f"observations must have shape (N, {self.n_features}), got {x.shape}.")
        n = x.shape[0]
        if n != self._n:
            self._buffers(n)
        if self._fold:
            h_in = self._x
            h_in[:, :-1] = x
        else:
            h_in = x if x.dtype == np.float32 else x.astype(np.float32)
        if out is None:
            out = np.empty((n, 2))
        plans = self._plans
        if len(plans) == 1:  # _run, inlined (a decision for one vehicle is a few microseconds)
            for w, b, h, tmp, hidden in plans[0]:
                np.dot(h_in, w, out=h)
                if b is not None:
                    h += b
                if hidden:
                    if self._relu:
                        np.maximum(h, 0.0, out=h)
                    else:
                        self._act(h, tmp)
                h_in = h
            z = h_in
        else:  # one agent per output column
            z = self._z2
            for i, plan in enumerate(plans):
                z[:, i] = self._run(plan, h_in)[:, 0]
        return self._squash(z, out)

    def _squash(self, z: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``TanhDelta``'s deterministic value of the last layer's ``z`` into ``out`` (N, 2)."""
        cols = self._cols
        if self._identity:
            np.tanh(z, out=out if cols == 2 else out[:, :1])
        else:
            np.tanh(z, out=z)
            z += 1.0
            z *= self._high - self._low
            z /= 2.0
            z += self._low
            out[:, :cols] = z
            np.clip(out, -1.0, 1.0, out=out)
        if cols == 1:
            out[:, 1] = self.mg2_rule
        return out


# -- the exported policy ---------------------------------------------------------------------------

_META_FIELDS = ("format_version", "system", "observation", "observation_size", "t_ref_nm", "v_ref_mps", "soc_obs_scale",
                "accel_ref_mps2", "soc_ref", "mg2_rule", "mg1_start_threshold", "mg1_min_load", "low", "high",
                "activation", "activation_param", "vehicle")
"""Fields every exported file's metadata has (docs/deployment.md)."""


def check_metadata(meta: Any, source: str) -> dict[str, Any]:
    """The metadata of an exported file, validated (ValueError naming the field and the file)."""
    if not isinstance(meta, dict):
        raise ValueError(f"{source}: the {METADATA_KEY!r} metadata is not a JSON object; re-export the policy with "
                         "`phev-marl export`.")
    missing = [k for k in _META_FIELDS if k not in meta]
    if missing:
        raise ValueError(f"{source}: the metadata lacks {missing}; re-export the policy with `phev-marl export`.")
    if meta["format_version"] != EXPORT_FORMAT_VERSION:
        raise ValueError(f"{source}: format_version {meta['format_version']!r}, this phev_marl reads version "
                         f"{EXPORT_FORMAT_VERSION}; re-export the policy with this version.")
    if meta["system"] not in SYSTEMS:
        raise ValueError(f"{source}: system must be one of {list(SYSTEMS)}, got {meta['system']!r}.")
    names = resolve_observation(meta["observation"])
    size = sum(OBSERVATION_FEATURES[n] for n in names)
    if meta["observation_size"] != size:
        raise ValueError(f"{source}: observation_size {meta['observation_size']!r} does not match the features "
                         f"{list(names)} ({size} entries); re-export the policy.")
    return meta


class ExportedPolicy(LearnedController):
    """An exported policy (``phev-marl export``) as a ``simulate`` controller; :meth:`load` reads a file.

    Args:
        meta: the file's metadata (:func:`check_metadata`).
        forward: observations ``(N, F)`` float32 -> env actions ``(N, 2)``.
        fmt: the format it came from (:data:`EXPORT_FORMATS`).
        path: the file.

    Example:
        >>> policy = ExportedPolicy.load("policy.npz")  # doctest: +SKIP
        >>> policy.act(np.zeros((1, policy.n_features), np.float32))  # doctest: +SKIP
        array([[-0.93,  0.41]])
    """

    name = "exported"

    def __init__(self, meta: dict[str, Any], forward: Callable[[np.ndarray], np.ndarray], fmt: str,
                 path: str | Path = "") -> None:
        meta = check_metadata(meta, str(path) or "metadata")
        super().__init__(meta["system"], meta["observation"], soc_ref=meta["soc_ref"], mg2_rule=meta["mg2_rule"],
                         mg1_start_threshold=meta["mg1_start_threshold"], mg1_min_load=meta["mg1_min_load"],
                         mg1_min_on_s=int(meta.get("mg1_min_on_s", 0)),  # 0 in files exported before it
                         braking_soc=bool(meta.get("braking_soc", False)),  # False in files exported before it
                         soc_ref_shift=float(meta.get("soc_ref_shift", 0.0)),  # 0 in files exported before it
                         charge_ceiling=meta.get("charge_ceiling"))  # None (off) in files exported before it
        self.meta = meta
        self.format = fmt
        self.path = Path(path)
        self._forward = forward
        self.n_features = int(meta["observation_size"])

    @classmethod
    def load(cls, path: str | Path, format: str | None = None) -> ExportedPolicy:
        """Read an exported policy; the format follows from the suffix (``.npz``, ``.onnx``, ``.pt``).

        ``numpy`` needs numpy only; ``onnx`` needs ``onnxruntime``; ``torchscript`` needs ``torch``.

        Raises:
            ValueError: the file does not exist, has an unknown suffix or lacks the metadata.
            ImportError: the runtime of its format is not installed (the message says what to install).
        """
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"exported policy {str(p)!r} does not exist; write one with "
                             "`phev-marl export run_dir=... format=numpy out=policy.npz`.")
        fmt = format if format is not None else format_of(p)
        if fmt not in EXPORT_FORMATS:
            raise ValueError(f"format must be one of {list(EXPORT_FORMATS)}, got {fmt!r}.")
        meta, forward = _LOADERS[fmt](p)
        return cls(meta, forward, fmt, p)

    def act(self, x: np.ndarray) -> np.ndarray:
        """Env actions ``(N, 2)`` as [u_mg1, u_mg2] in [-1, 1] for observations ``x`` (N, features) float32."""
        return self._forward(x)

    actions = act

    def check_layout(self, layout: ObservationLayout) -> None:
        """The vehicle must scale the observation as the one the policy was trained on."""
        ours = {"t_ref_nm": layout.t_ref_nm, "v_ref_mps": layout.v_ref_mps, "soc_obs_scale": SOC_OBS_SCALE,
                "accel_ref_mps2": ACCEL_REF_MPS2}
        for key, value in ours.items():
            if not math.isclose(float(self.meta[key]), float(value), rel_tol=1e-9):
                raise ValueError(
                    f"{self.path}: the policy was trained with {key}={self.meta[key]!r} (vehicle "
                    f"{self.meta['vehicle']!r}), this vehicle and phev_marl give {value!r}; drive it with the "
                    "vehicle it was trained on.")

    def __repr__(self) -> str:
        return f"ExportedPolicy(format={self.format!r}, system={self.system!r}, path={str(self.path)!r})"


def _load_numpy(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    with np.load(path, allow_pickle=False) as f:
        if METADATA_KEY not in f:
            raise ValueError(f"{path}: no {METADATA_KEY!r} entry; it was not written by `phev-marl export`.")
        meta = check_metadata(json.loads(str(f[METADATA_KEY])), str(path))
        n_nets, n_layers = int(f["n_nets"]), int(f["n_layers"])
        weights = [[(f[f"net{i}_w{j}"], f[f"net{i}_b{j}"]) for j in range(n_layers)] for i in range(n_nets)]
    actor = NumpyActor(weights, meta["activation"], meta["activation_param"], meta["system"],
                       np.asarray(meta["low"]), np.asarray(meta["high"]), meta["mg2_rule"])
    if actor.n_features != meta["observation_size"]:
        raise ValueError(f"{path}: the first layer takes {actor.n_features} inputs, the metadata's observation "
                         f"has {meta['observation_size']}; re-export the policy.")
    return meta, actor


def _load_onnx(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise ImportError(f"running {path} needs onnxruntime: pip install 'phev-marl[export]'") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    props = sess.get_modelmeta().custom_metadata_map
    if METADATA_KEY not in props:
        raise ValueError(f"{path}: no {METADATA_KEY!r} metadata; it was not written by `phev-marl export`.")
    meta = check_metadata(json.loads(props[METADATA_KEY]), str(path))
    name_in = sess.get_inputs()[0].name
    name_out = sess.get_outputs()[0].name

    def forward(x: np.ndarray) -> np.ndarray:
        return sess.run([name_out], {name_in: np.ascontiguousarray(x, dtype=np.float32)})[0].astype(np.float64)

    return meta, forward


def _load_torchscript(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    try:
        import torch
    except ImportError as exc:
        raise ImportError(f"running {path} needs torch: pip install torch") from exc
    extra = {f"{METADATA_KEY}.json": ""}
    module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    if not extra[f"{METADATA_KEY}.json"]:
        raise ValueError(f"{path}: no {METADATA_KEY}.json extra file; it was not written by `phev-marl export`.")
    meta = check_metadata(json.loads(extra[f"{METADATA_KEY}.json"]), str(path))
    module.eval()

    def forward(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy().astype(np.float64)

    return meta, forward


_LOADERS: dict[str, Callable[[Path], tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]]] = {
    "numpy": _load_numpy, "onnx": _load_onnx, "torchscript": _load_torchscript}
