"""Any library's policy as a ``simulate`` controller: observations in, the env's actions out.

:class:`FunctionPolicy` is a :class:`~phev_marl.control.learned.LearnedController` (the env's
observation builder and :class:`~phev_marl.envs.rules.DrivingRules`, so it drives exactly as the env
does) whose actions come from a policy of another library. :func:`actions_function` accepts:

* a plain function ``obs (N, F) float32 -> actions`` (numpy arrays, or anything ``np.asarray`` reads);
* an object with ``predict(obs, deterministic=True) -> (actions, state)`` (a Stable-Baselines3 model);
* a ``torch.nn.Module`` or any callable that takes a ``torch.Tensor`` (``on="torch"``): it gets
  ``torch.from_numpy(obs)`` under ``torch.no_grad()``; a tensor it returns is read back to numpy;
* a TorchRL / tensordict module (it has ``in_keys`` and ``out_keys``): called on a ``TensorDict``
  holding the observation under its first in-key; the action is read from its ``"action"`` out-key
  (else its last out-key);
* for the two-agent env, a dict ``{"mg1": f, "mg2": g}`` of any of these (the same object twice for a
  shared policy): each gets its own agent's observation (they differ in the agent features) and
  returns its own command, shape (N,) or (N, 1).

torch and tensordict are never imported here: a module of theirs is recognised only when they are
already loaded (``sys.modules``).

The actions are the env's (docs/env.md): ``[u_mg1, u_mg2]`` in [-1, 1], shape (N, 2), for the
``multi`` and ``joint`` systems (``MultiModePHEV-Joint-v0``); ``u_mg1`` alone, shape (N,) or (N, 1),
for ``single`` (``MultiModePHEV-Single-v0``: MG2 at its fixed command). Actions outside [-1, 1] are
clipped, as the env clips them.

Example:
    >>> import numpy as np
    >>> from phev_marl.sim import simulate
    >>> ctrl = FunctionPolicy(lambda obs: np.tile([-1.0, 1.0], (obs.shape[0], 1)))  # MG1 idle, MG2 full
    >>> simulate(ctrl, "udds", 0.5).summary["mode_share_ev"] > 0.99
    True
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from phev_marl.control.learned import SYSTEMS, LearnedController
from phev_marl.envs.options import EnvOptions

__all__ = ["FunctionPolicy", "actions_function"]

ActionsFunction = Callable[[np.ndarray], np.ndarray]


def _torch_module_type() -> type | None:
    torch = sys.modules.get("torch")
    return torch.nn.Module if torch is not None else None


def _to_numpy(value: Any, source: str) -> np.ndarray:
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().numpy()
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source} returned {type(value).__name__}, not an array of actions: {exc}.") from None


def _single(policy: Any, on: str | None) -> ActionsFunction:
    """One policy object as ``obs (N, F) float32 -> actions`` (numpy, any shape)."""
    name = type(policy).__name__
    if hasattr(policy, "predict") and callable(policy.predict) and on is None:
        def predict(obs: np.ndarray) -> np.ndarray:
            return _to_numpy(policy.predict(obs, deterministic=True)[0], f"{name}.predict")
        return predict
    if not callable(policy):
        raise ValueError(f"policy must be a function obs -> actions, an object with predict(obs, deterministic=True) "
                         f"(Stable-Baselines3), a torch module or a dict of them per agent; got {name}.")
    if hasattr(policy, "in_keys") and hasattr(policy, "out_keys") and "tensordict" in sys.modules:
        torch, tensordict = sys.modules["torch"], sys.modules["tensordict"]
        in_key = list(policy.in_keys)[0]
        out_keys = list(policy.out_keys)
        out_key = "action" if "action" in out_keys else out_keys[-1]

        def tensordict_module(obs: np.ndarray) -> np.ndarray:
            td = tensordict.TensorDict({in_key: torch.from_numpy(obs)}, batch_size=[obs.shape[0]])
            with torch.no_grad():
                return _to_numpy(policy(td)[out_key], f"{name} (out-key {out_key!r})")
        return tensordict_module
    module_type = _torch_module_type()
    if on == "torch" or (module_type is not None and isinstance(policy, module_type)):
        if "torch" not in sys.modules:
            raise ValueError("on='torch' needs torch imported by the caller (the policy's library imports it).")
        torch = sys.modules["torch"]

        def torch_module(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return _to_numpy(policy(torch.from_numpy(obs)), name)
        return torch_module
    if on not in (None, "numpy"):
        raise ValueError(f"on must be None, 'numpy' or 'torch', got {on!r}.")
    return lambda obs: _to_numpy(policy(obs), name)


def actions_function(policy: Any, on: str | None = None) -> ActionsFunction | dict[str, ActionsFunction]:
    """``policy`` (see the module docstring) as a numpy function, or a dict of them per agent.

    Args:
        policy: the policy.
        on: ``None`` (tell from the object), ``"numpy"`` (call it on numpy arrays) or ``"torch"``
            (call it on tensors, e.g. a plain function written for torch).
    """
    if isinstance(policy, Mapping):
        if set(policy) != {"mg1", "mg2"}:
            raise ValueError(f"a policy per agent is a dict with the keys 'mg1' and 'mg2', got {sorted(policy)}.")
        return {agent: _single(p, on) for agent, p in policy.items()}
    return _single(policy, on)


class FunctionPolicy(LearnedController):
    """A policy of any library as a simulator controller (see the module docstring).

    Args:
        policy: the policy (:func:`actions_function`).
        system: ``multi`` (default: the two-agent env; a dict per agent, or one function giving both
            commands), ``joint`` (one actor, both commands) or ``single`` (u_mg1 only).
        options: the env options it was trained with (default: ``EnvOptions()``, the default env); its
            ``charge_ceiling`` is applied at drive time, as for every learned controller.
        mg2_rule: MG2's fixed command for ``single`` (required there: the env's ``u_mg2_constant``).
        on: as :func:`actions_function`.
        soc_ref_shift: as :class:`~phev_marl.control.learned.LearnedController`.
        name: the label of its rows in a comparison.

    Raises:
        ValueError: an unknown system, a per-agent dict for a one-actor system, or (while driving) actions
            of the wrong shape or not finite.
    """

    def __init__(self, policy: Any, system: str = "multi", options: EnvOptions | None = None,
                 mg2_rule: float | None = None, on: str | None = None, soc_ref_shift: float | np.ndarray = 0.0,
                 name: str = "policy") -> None:
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {list(SYSTEMS)}, got {system!r}.")
        if system == "single" and mg2_rule is None:
            raise ValueError("a 'single' policy needs mg2_rule, MG2's fixed command in [-1, 1] (the env's "
                             "u_mg2_constant; phev_marl.evaluation.evaluate_policy passes MultiModePHEV-Single-v0's).")
        super().__init__(system, options, mg2_rule=0.0 if mg2_rule is None else mg2_rule, soc_ref_shift=soc_ref_shift)
        self.policy = policy
        self._fn = actions_function(policy, on)
        if isinstance(self._fn, dict) and system != "multi":
            raise ValueError(f"a policy per agent (dict mg1/mg2) needs system='multi', got system={system!r}.")
        self.name = name
        self._buf = np.zeros((0, 2))

    def _columns(self, a: np.ndarray, n: int, cols: int, source: str) -> np.ndarray:
        if not (a.shape == (n, cols) or (cols == 1 and a.shape == (n,))):
            want = f"({n}, {cols})" + (f" or ({n},)" if cols == 1 else "")
            raise ValueError(f"{source} gave actions of shape {a.shape} for {n} observations; expected {want} "
                             f"(the {self.system!r} system's actions, docs/env.md).")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{source} gave NaN or inf actions; a policy must return finite actions in [-1, 1].")
        return a.reshape(n, cols)

    def actions(self, x: np.ndarray) -> np.ndarray:
        """The env actions ``(N, 2)`` of the wrapped policy for observations ``x`` (N, features) float32."""
        n = x.shape[0]
        if self._buf.shape[0] != n:
            self._buf = np.zeros((n, 2))
        out = self._buf
        if isinstance(self._fn, dict):
            out[:, 0] = self._columns(self._fn["mg1"](x.copy()), n, 1, "the mg1 policy")[:, 0]
            out[:, 1] = self._columns(self._fn["mg2"](self.agent_observation(x, 1)), n, 1, "the mg2 policy")[:, 0]
        elif self.system == "single":
            out[:, 0] = self._columns(self._fn(x.copy()), n, 1, "the policy")[:, 0]
        else:
            out[:] = self._columns(self._fn(x.copy()), n, 2, "the policy")
        return self._fixed_rules(out)

    def __repr__(self) -> str:
        return f"FunctionPolicy(name={self.name!r}, system={self.system!r}, policy={type(self.policy).__name__})"
