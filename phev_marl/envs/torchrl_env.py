"""The native batched TorchRL env: N vehicles in one :class:`~phev_marl.envs.core.BatchedCore`, one kernel call a step.

:class:`PHEVTorchRLEnv` is an :class:`~torchrl.envs.EnvBase` with ``batch_size=[num_envs]``, built the
way ``torchrl.envs.libs.vmas.VmasEnv`` exposes a batched multi-agent simulator. Its keys and specs are
exactly those of TorchRL's own wrappers over the single envs, with the batch dimension in front, so
the same learner code consumes either:

* ``system="multi"``: as ``PettingZooWrapper(multimode_phev_v0.parallel_env(...),
  group_map=MarlGroupMapType.ALL_IN_ONE_GROUP)``: the group ``"agents"`` (``mg1``, ``mg2``) with
  ``("agents", "observation")`` ``[N, 2, obs]``, ``("agents", "action")`` ``[N, 2, 1]``,
  ``("agents", "reward")`` ``[N, 2, 1]``, ``("agents", "done" | "terminated" | "truncated")``
  ``[N, 2, 1]``, ``("agents", "info", <key>)`` ``[N, 2]`` and the root ``done``, ``terminated``,
  ``truncated`` ``[N, 1]``;
* ``system="single"`` / ``"joint"``: as ``GymWrapper`` over ``MultiModePHEV-Single-v0`` /
  ``-Joint-v0``: ``observation`` ``[N, obs]``, ``action`` ``[N, 1]`` / ``[N, 2]``, ``reward``
  ``[N, 1]``, ``done`` / ``terminated`` / ``truncated`` ``[N, 1]``, info entries ``[N]`` at the root.

Partial resets come in as the ``"_reset"`` mask (``[N, 1]`` at the root, or per group); only the
vehicles it marks draw a new episode, the others keep their state. ``set_seed(seed)`` gives vehicle
``i`` the random stream of a single env reset with ``seed=vehicle_seeds(seed, N)[i]``.

This module imports torch and torchrl (the ``train`` extra); the rest of :mod:`phev_marl.envs` does
not.

Example:
    >>> from phev_marl.envs import make_torchrl_env
    >>> env = make_torchrl_env("multi", num_envs=4, cycle="udds", seed=0)
    >>> td = env.rand_step(env.reset())
    >>> td["next", "agents", "reward"].shape
    torch.Size([4, 2, 1])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium.utils import seeding
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from phev_marl._validate import number as finite_number
from phev_marl.envs.actions import joint_commands, single_commands
from phev_marl.envs.core import AGENTS, INFO_KEYS, BatchedCore, load_generator_states, vehicle_seeds
from phev_marl.envs.options import MULTI_ONLY_OPTIONS
from phev_marl.envs.observation import check_one_actor

__all__ = ["GROUP", "SYSTEMS", "PHEVTorchRLEnv"]

GROUP = "agents"
"""The one group holding both agents (``MarlGroupMapType.ALL_IN_ONE_GROUP``)."""

SYSTEMS: tuple[str, ...] = ("multi", "single", "joint")
"""``multi``: two agents (``multimode_phev_v0``); ``single``: one actor on MG1, MG2 by rule
(``MultiModePHEV-Single-v0``); ``joint``: one actor on both machines (``MultiModePHEV-Joint-v0``)."""

_ACTION_NAMES = {
    "multi": ("agent 'mg1'", "agent 'mg2'"),
    "single": ("u_mg1 (action[0])", "u_mg2 (action[1])"),
    "joint": ("u_mg1 (action[0])", "u_mg2 (action[1])"),
}


class PHEVTorchRLEnv(EnvBase):
    """``num_envs`` vehicles as one batched TorchRL env (see the module docstring for the keys).

    Args:
        system: ``"multi"``, ``"single"`` or ``"joint"``.
        num_envs: number of vehicles N (the env's ``batch_size`` is ``[N]``).
        seed: seed of the per-vehicle streams (``None``: unseeded until ``set_seed``).
        info_keys: the info entries to emit (default all of :data:`~phev_marl.envs.core.INFO_KEYS`,
            as TorchRL's wrappers do; fewer keys make each step cheaper).
        u_mg2_constant: MG2's fixed command of the ``single`` system (as ``MultiModePHEV-Single-v0``).
        device: torch device of the tensors (the physics runs on the CPU).
        **env_kwargs: those of ``multimode_phev_v0.parallel_env``: ``options`` (an
            :class:`~phev_marl.envs.options.EnvOptions`) or ``preset``, ``vehicle``, ``soc_window`` and
            single options as overrides (the two-agent rewards' options only for ``multi``;
            ``render_mode`` is not supported). None: the default env, the one ``phev-marl train`` trains.
    """

    def __init__(self, system: str = "multi", num_envs: int = 1, seed: int | None = None,
                 info_keys: Sequence[str] | None = None, u_mg2_constant: float = 1.0,
                 device: Any = "cpu", **env_kwargs: Any) -> None:
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {list(SYSTEMS)}, got {system!r}.")
        for name in MULTI_ONLY_OPTIONS:
            if system != "multi" and name in env_kwargs:
                raise ValueError(f"{name} applies to system='multi' only (the hand-shaking rewards); got it "
                                 f"for system={system!r}: drop it.")
        if "render_mode" in env_kwargs:
            raise ValueError("render_mode is not supported by the batched TorchRL env; render a single env instead.")
        keys = INFO_KEYS if info_keys is None else tuple(info_keys)
        unknown = [k for k in keys if k not in INFO_KEYS]
        if unknown:
            raise ValueError(f"unknown info_keys {unknown}; choose from {list(INFO_KEYS)}.")
        self.system = system
        self.info_keys = keys
        self.u_mg2_constant = finite_number("u_mg2_constant", u_mg2_constant, low=-1.0, high=1.0)
        self.core = BatchedCore(num_envs, **env_kwargs)  # validates every env option
        self.options = self.core.options
        """The env's options (:class:`~phev_marl.envs.options.EnvOptions`)."""
        if system == "joint":
            check_one_actor(self.core.observation, "joint system")
        n = self.core.n
        super().__init__(device=device, batch_size=torch.Size([n]))
        self._rngs: list[np.random.Generator] = []
        self._make_specs()
        self._u = np.zeros((n, 2))
        if seed is not None:
            self.set_seed(seed)

    # -- specs -----------------------------------------------------------------------------------

    def _make_specs(self) -> None:
        n, obs = self.core.n, self.core.obs_size
        dev = self.device
        bool_spec = lambda shape: Categorical(n=2, shape=shape, dtype=torch.bool, device=dev)  # noqa: E731
        done_root = {key: bool_spec((n, 1)) for key in ("done", "terminated", "truncated")}
        if self.system == "multi":
            group_obs: dict[str, Any] = {
                "observation": Bounded(-1.0, 1.0, (n, 2, obs), dtype=torch.float32, device=dev)}
            if self.info_keys:
                group_obs["info"] = Composite({k: Unbounded((n, 2), dtype=torch.float32, device=dev)
                                               for k in self.info_keys}, shape=(n, 2), device=dev)
            self.observation_spec = Composite({GROUP: Composite(group_obs, shape=(n, 2), device=dev)}, shape=(n,),
                                              device=dev)
            self.action_spec = Composite({GROUP: Composite(
                {"action": Bounded(-1.0, 1.0, (n, 2, 1), dtype=torch.float32, device=dev)}, shape=(n, 2), device=dev)},
                shape=(n,), device=dev)
            self.reward_spec = Composite({GROUP: Composite(
                {"reward": Unbounded((n, 2, 1), dtype=torch.float32, device=dev)}, shape=(n, 2), device=dev)},
                shape=(n,), device=dev)
            group_done = {key: bool_spec((n, 2, 1)) for key in ("done", "terminated", "truncated")}
            self.done_spec = Composite({**done_root, GROUP: Composite(group_done, shape=(n, 2), device=dev)},
                                       shape=(n,), device=dev)
        else:
            m = 1 if self.system == "single" else 2
            obs_specs: dict[str, Any] = {"observation": Bounded(-1.0, 1.0, (n, obs), dtype=torch.float32, device=dev)}
            for k in self.info_keys:
                obs_specs[k] = Unbounded((n,), dtype=torch.float32, device=dev)
            self.observation_spec = Composite(obs_specs, shape=(n,), device=dev)
            self.action_spec = Bounded(-1.0, 1.0, (n, m), dtype=torch.float32, device=dev)
            self.reward_spec = Unbounded((n, 1), dtype=torch.float32, device=dev)
            self.done_spec = Composite(done_root, shape=(n,), device=dev)

    # -- seeding ---------------------------------------------------------------------------------

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._rngs = [seeding.np_random()[0] for _ in range(self.core.n)]
        else:
            self._rngs = [seeding.np_random(s)[0] for s in vehicle_seeds(int(seed), self.core.n)]

    @property
    def vehicle_rngs(self) -> list[np.random.Generator]:
        """The per-vehicle generators (created unseeded on first use if ``set_seed`` was never called)."""
        if not self._rngs:
            self._set_seed(None)
        return self._rngs

    # -- episode state ---------------------------------------------------------------------------

    def episode_state(self) -> dict[str, Any]:
        """Every vehicle's running episode, to continue it later in another env of the same options
        and ``num_envs`` (:meth:`load_episode_state`): the core's state
        (:meth:`BatchedCore.state_dict <phev_marl.envs.core.BatchedCore.state_dict>`: cycle variant,
        step, SoC, target, rules, last rewards and info of each vehicle) and each vehicle's generator
        state (what its next reset draws). Numpy arrays and Python values (not ``nn.Module.state_dict``,
        which holds the module's tensors)."""
        return {"core": self.core.state_dict(), "rngs": [g.bit_generator.state for g in self.vehicle_rngs]}

    def load_episode_state(self, state: dict[str, Any]) -> None:
        """Continue the episodes :meth:`episode_state` returned: the next step of every vehicle, and
        every later reset, are those the saved env would have made.

        Raises:
            ValueError: a state of another env (other options or number of vehicles), naming the entry.
        """
        load_generator_states(self.vehicle_rngs, state["rngs"])
        self.core.load_state_dict(state["core"])

    # -- reset and step --------------------------------------------------------------------------

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        if tensordict is None:
            return None
        masks = [tensordict.get(key, None) for key in ("_reset", (GROUP, "_reset"))]
        masks = [m.reshape(self.core.n, -1).any(-1) for m in masks if m is not None]
        if not masks:
            return None
        mask = masks[0] if len(masks) == 1 else masks[0] | masks[1]
        return mask.cpu().numpy()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        rngs = self.vehicle_rngs
        if mask is None or mask.all():
            idx = np.arange(self.core.n)
        else:
            idx = np.flatnonzero(mask)
        self.core.reset(idx, [rngs[i] for i in idx.tolist()])
        return self._output(with_reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        core = self.core
        if np.any(core.done):  # before the actions are read: a rejected step changes no counter
            raise ValueError("step() reached a vehicle whose episode has ended; reset it first (pass a '_reset' mask, "
                             "or use a collector or rollout, which do this).")
        n, names = core.n, _ACTION_NAMES[self.system]
        key = (GROUP, "action") if self.system == "multi" else "action"
        action = tensordict.get(key, None)
        if not isinstance(action, torch.Tensor):
            raise ValueError(f"step() needs the action at key {key!r} of the tensordict, got "
                             f"{'none' if action is None else type(action).__name__}; set it (e.g. td = "
                             "env.rand_action(td), or run the policy) before env.step(td).")
        act = action.detach().cpu().numpy()
        if self.system == "multi":
            u = joint_commands(core, self._u, act.reshape(n, 2) if act.size == 2 * n else act, (n, 2), "the agents",
                               names)
        elif self.system == "single":
            u = single_commands(core, self._u, act, (n, 1), "action", self.u_mg2_constant, names[0])
        else:
            u = joint_commands(core, self._u, act, (n, 2), "action", names)
        core.advance(u[:, 0], u[:, 1])
        return self._output(with_reward=True)

    def _output(self, with_reward: bool) -> TensorDictBase:
        core = self.core
        n = core.n
        dev = self.device
        obs = torch.from_numpy(core.observe())
        terminated = torch.from_numpy(core.failed.copy()).reshape(n, 1)
        truncated = torch.from_numpy(core.truncated).reshape(n, 1)
        done = terminated | truncated
        info = core.info_arrays(self.info_keys) if self.info_keys else {}
        if self.system == "multi":
            group: dict[str, torch.Tensor] = {
                "observation": torch.from_numpy(core.layout.agent_observations(obs.numpy(), core.prev_u)),
                "done": done.unsqueeze(1).expand(n, 2, 1).clone(),
                "terminated": terminated.unsqueeze(1).expand(n, 2, 1).clone(),
                "truncated": truncated.unsqueeze(1).expand(n, 2, 1).clone(),
            }
            if with_reward:
                r1, r2 = core.agent_rewards()
                group["reward"] = torch.from_numpy(np.stack([r1, r2], axis=1).astype(np.float32)).unsqueeze(-1)
            if info:
                both = np.empty((len(self.info_keys), n, 2), dtype=np.float32)
                for j, key in enumerate(self.info_keys):
                    both[j] = info[key][:, None]
                if "r_local" in info:
                    j = self.info_keys.index("r_local")
                    both[j, :, 1] = core.r_engine  # mg2's own local term (zero after a reset, as the info)
                group["info"] = TensorDict({k: torch.from_numpy(both[j]) for j, k in enumerate(self.info_keys)},
                                           batch_size=(n, 2), device=dev)
            source: dict[str, Any] = {
                GROUP: TensorDict(group, batch_size=(n, 2), device=dev),
                "done": done, "terminated": terminated, "truncated": truncated,
            }
        else:
            source = {"observation": obs, "done": done, "terminated": terminated, "truncated": truncated}
            if with_reward:
                source["reward"] = torch.from_numpy(core.single_reward().astype(np.float32)).reshape(n, 1)
            for key in self.info_keys:
                source[key] = torch.from_numpy(info[key].astype(np.float32))
        return TensorDict(source, batch_size=(n,), device=dev)

    @property
    def agents(self) -> tuple[str, ...]:
        """Agent names in the order of the agent dimension (``multi``), or the one actor."""
        return AGENTS if self.system == "multi" else (("mg1",) if self.system == "single" else ("joint",))
