"""DDPG learners built from TorchRL parts: two agents (IDDPG / MADDPG), single-agent, joint.

One :class:`Learner` bundles what the training loop needs: the TorchRL environment, the
deterministic actor, the exploration policy (actor + Ornstein-Uhlenbeck noise), the critic, the
``DDPGLoss`` with its TD(0) value estimator, the soft target updater, the two Adam optimisers and the
keys of the tensordicts. :func:`build_learner` makes one from a validated config.

* ``agent.system=multi``: ``multimode_phev_v0`` (the batched TorchRL env, or ``PettingZooWrapper``)
  with both agents in one group ``"agents"`` (``MarlGroupMapType.ALL_IN_ONE_GROUP``): one
  :class:`~phev_marl.train.nets.GroupedMLP` actor with separate parameters per agent (the layout of
  TorchRL's ``MultiAgentMLP(share_params=False)``, computed with one batched matmul per layer), one
  OU module whose noise has one independent process per agent (and per vehicle), and one
  ``GroupedMLP`` critic: ``centralized=False`` (IDDPG, each critic sees its own observation and
  action, the paper) or ``centralized=True`` (MADDPG).
* ``agent.system=single``: ``phev_marl/MultiModePHEV-Single-v0`` through ``GymWrapper`` (u_mg1).
* ``agent.system=joint``: ``phev_marl/MultiModePHEV-Joint-v0`` through ``GymWrapper`` ([u_mg1, u_mg2]).

Network depth is the number of hidden layers (``agent.actor_depth=3`` is the paper's 3-layer actor).

Example:
    >>> from phev_marl.train.config import default_config
    >>> learner = build_learner(default_config())
    >>> learner.agents
    ('mg1', 'mg2')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs import EnvBase, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, MultiAgentMLP, OrnsteinUhlenbeckProcessModule, TanhModule
from torchrl.objectives import DDPGLoss, SoftUpdate, TD3Loss, ValueEstimators

from phev_marl.envs import make_torchrl_env, multimode_phev_v0
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.envs.options import EnvOptions
from phev_marl.train.config import env_options
from phev_marl.train.nets import ForeachSoftUpdate, GroupedMLP

__all__ = ["Learner", "LearnerKeys", "PREACT_BOUND", "build_env", "build_learner", "preact_hinge"]

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU,
}
GYM_IDS: dict[str, str] = {
    "single": "phev_marl/MultiModePHEV-Single-v0",
    "joint": "phev_marl/MultiModePHEV-Joint-v0",
}
"""Gymnasium id of each single-actor system."""

GROUP = "agents"
"""The one TorchRL group holding both agents (``ALL_IN_ONE_GROUP``)."""


EPISODE_INFO_KEYS: tuple[str, ...] = ("fuel_g", "fuel_corrected_g", "soc", "soc_initial", "action_clipped",
                                      "distance_km")
"""Env info entries the trainer reads (at episode ends) for the Gymnasium systems."""


def _float_info_reader(keys: list[str]) -> Any:
    from torchrl.envs.gym_like import default_info_dict_reader

    class _Reader(default_info_dict_reader):
        """TorchRL's info reader wants numpy values; the envs' info values are Python floats."""

        def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
            info = {k: np.asarray(info_dict[k], dtype=np.float32) for k in self.keys if k in info_dict}
            return super().__call__(info, tensordict)

    return _Reader(keys)


@dataclass(frozen=True)
class LearnerKeys:
    """Tensordict keys of one learner (nested under ``"agents"`` for the multi-agent system)."""

    observation: Any
    action: Any
    reward: Any
    done: Any
    terminated: Any
    episode_reward: Any
    info_prefix: tuple[str, ...]

    def info(self, name: str) -> Any:
        """The key of an env info entry (``fuel_g``, ``soc`` ...)."""
        return (*self.info_prefix, name) if self.info_prefix else name

    @property
    def replay(self) -> list[Any]:
        """The entries a transition needs in the replay buffer (everything the loss reads)."""
        nxt = lambda k: ("next", *k) if isinstance(k, tuple) else ("next", k)  # noqa: E731
        return [self.observation, self.action, nxt(self.observation), nxt(self.reward), nxt(self.done),
                nxt(self.terminated)]


PREACT_BOUND = 3.0
"""Pre-tanh magnitude the actor penalty tolerates: ``tanh(3) = 0.995``, so every action but the last
half percent of each end of the range stays reachable without a penalty (MG1's EV edge, load fraction
0.02, lies at a pre-tanh value of -1.95)."""


def preact_hinge(preact: torch.Tensor, bound: float = PREACT_BOUND) -> torch.Tensor:
    """``mean(relu(|z| - bound)^2)`` over a batch of the actor's pre-tanh outputs ``z``.

    DDPG's actor gradient reaches the network through ``1 - tanh(z)^2``, which vanishes once ``|z|``
    is large: an actor driven to a corner of the action box (MG1 idle, MG2 at full regeneration) stays
    there whatever the critic learns later (seen in training: pre-tanh values of -5 to -60 for a whole
    run, experiments/soc_weights_and_saturation/). The hinge is zero inside ``[-bound, bound]`` and pulls a saturated output
    back towards it; added to the actor loss with weight ``agent.preact_penalty``.

    Example:
        >>> round(float(preact_hinge(torch.tensor([0.5, -5.0, 4.0]))), 4)  # (0 + 4 + 1) / 3
        1.6667
    """
    return torch.relu(preact.abs() - bound).square().mean()


@dataclass
class Learner:
    """Everything one DDPG system needs to act, explore and learn.

    Attributes:
        system: ``multi``, ``single`` or ``joint``.
        agents: agent names, in the order of the agent dimension (``("mg1", "mg2")``, ``("mg1",)``
            or ``("joint",)``).
        env: the TorchRL env (with ``InitTracker``, ``RewardSum`` and an optional ``StepCounter``).
        policy: the deterministic actor (``TanhDelta`` over an MLP), what evaluation runs.
        exploration: ``policy`` followed by the OU noise, what the collector runs.
        ou: the ``OrnsteinUhlenbeckProcessModule`` (``.step(frames)`` anneals its ``eps``).
        critic: the Q network.
        loss: the ``DDPGLoss`` (holds the actor, critic and their target parameters).
        target_updater: ``SoftUpdate(loss, tau)``.
        actor_optim: Adam over the actor parameters (weight decay = L2).
        critic_optim: Adam over the critic parameters.
        keys: the tensordict keys.
    """

    system: str
    agents: tuple[str, ...]
    env: EnvBase
    policy: TensorDictSequential
    exploration: TensorDictSequential
    ou: OrnsteinUhlenbeckProcessModule
    critic: TensorDictSequential
    loss: DDPGLoss | TD3Loss
    target_updater: SoftUpdate
    actor_optim: torch.optim.Optimizer
    critic_optim: torch.optim.Optimizer
    keys: LearnerKeys
    env_options: EnvOptions  # the env's options (observation, target, driving rules, the supervisor's ceiling)
    actor_net: nn.Module
    lr_decay: tuple[int, float] = (0, 1.0)  # (agent.lr_decay_frames, agent.lr_end_fraction): 0 frames = constant
    algorithm: str = "ddpg"  # ddpg | td3
    policy_delay: int = 1  # actor and target updates every k critic updates (TD3)
    preact_penalty: float = 0.0  # weight of the pre-tanh hinge penalty on the actor (0: the loss's own actor loss)
    preact_bound: float = 3.0  # pre-tanh magnitude the hinge tolerates
    actor_warmup_updates: int = 0  # the first k updates train the critics only
    policy_ema_tau: float = 0.0  # rate of the averaged actor (0: none; validation scores the online actor)
    _n_updates: int = 0
    _ema: dict[str, torch.Tensor] | None = None  # the averaged actor weights (actor_net.state_dict() keys)
    _ema_live: list[torch.Tensor] | None = None  # the actor's weights they follow, in the same order

    @property
    def observation_features(self) -> tuple[str, ...]:
        """The observed features (``env_options.observation``)."""
        return self.env_options.observation

    def __post_init__(self) -> None:
        if self.policy_ema_tau > 0.0:
            live = {k: v for k, v in self.actor_net.state_dict().items() if v.is_floating_point()}
            self._ema = {k: v.detach().clone() for k, v in live.items()}
            self._ema_live = list(live.values())

    def policy_state(self) -> dict[str, torch.Tensor] | None:
        """The actor weights validation scores and the selection keeps (a ``state_dict`` of
        :attr:`actor_net`): the exponential moving average of the actor's weights with
        ``agent.policy_ema_tau > 0``, else ``None`` (the online actor).

        The average moves after every actor step, ``w_avg <- w_avg + tau * (w - w_avg)``, so it
        spans about ``1 / tau`` actor steps; it does not act in training (the collector runs the
        online actor). Weight averaging along the trajectory damps the policy's swings between
        checkpoints (Nikishin et al. 2018, "Improving stability in deep reinforcement learning
        with weight averaging").
        """
        return None if self._ema is None else {k: v.clone() for k, v in self._ema.items()}

    def actor_copies(self) -> list[nn.Module]:
        """Plain per-agent copies of the actor MLPs (detached), for fast evaluation.

        For the multi-agent system, one ``nn.Sequential`` per agent in :attr:`agents` order (the
        ``MultiAgentMLP`` runs agents through ``vmap``, which costs about 1 ms per call on tiny
        inputs); otherwise a one-element list. The policy's action is
        ``low + (high - low) * (tanh(net(obs)) + 1) / 2`` (``TanhDelta``'s deterministic value).
        """
        import copy

        net = self.actor_net
        if isinstance(net, GroupedMLP):
            return net.agent_mlps()
        if isinstance(net, MultiAgentMLP):
            copies = []
            for i in range(net.n_agents):
                m = copy.deepcopy(net._empty_net)
                net.params[i].detach().clone().to_module(m)
                copies.append(m.eval())
            return copies
        return [copy.deepcopy(net).eval()]

    @property
    def action_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)`` of the action spec (shape ``(n_agents, 1)`` or ``(n_actions,)``)."""
        space = self.env.full_action_spec_unbatched[self.keys.action].space
        return space.low.clone(), space.high.clone()

    def update(self, batch: TensorDictBase) -> tuple[float, float]:
        """One gradient step of the critic(s) and (every ``policy_delay`` updates) the actor on
        ``batch``, then the soft target update.

        Backward runs once on the summed losses before either optimiser steps: stepping the critic
        first would change, in place, tensors the actor loss still needs (an autograd error). The
        actor loss reads the critic through detached parameters, so it puts no gradient on the critic.
        With TD3 (``agent.algorithm=td3``) the actor and the targets move only every
        ``agent.td3.policy_delay`` updates (Fujimoto et al. 2018, "delayed policy updates").

        Returns:
            ``(loss_actor, loss_value)`` as floats (the last actor loss computed).
        """
        losses = self.loss(batch)
        value_key = "loss_qvalue" if self.algorithm == "td3" else "loss_value"
        self._n_updates += 1
        warming_up = self._n_updates <= self.actor_warmup_updates  # critics only; the targets still follow
        actor_step = self._n_updates % self.policy_delay == 0 and not warming_up
        total = losses[value_key] + losses["loss_actor"] if actor_step else losses[value_key]
        if actor_step and self.preact_penalty > 0.0:
            # through the loss's own actor parameters (what actor_optim steps), as the loss's actor term
            with self.loss.actor_network_params.to_module(self.loss.actor_network):
                preact = self.actor_net(batch[self.keys.observation])
            total = total + self.preact_penalty * preact_hinge(preact, self.preact_bound)
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        total.backward()
        if actor_step:
            self.actor_optim.step()
        self.critic_optim.step()
        if actor_step or warming_up:
            self.target_updater.step()
        if actor_step and self._ema is not None:
            with torch.no_grad():
                torch._foreach_lerp_(list(self._ema.values()), self._ema_live, self.policy_ema_tau)
        return float(losses["loss_actor"].detach()), float(losses[value_key].detach())

    def make_replay_buffer(self, size: int) -> TensorDictReplayBuffer:
        """A uniform replay buffer of ``size`` transitions on CPU memory. It has no fixed batch size:
        the trainer draws ``k * batch_size`` transitions at once for a round of k updates."""
        return TensorDictReplayBuffer(storage=LazyTensorStorage(size), sampler=RandomSampler())

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers and the noise annealing state."""
        return {
            "loss": self.loss.state_dict(),
            "actor_optim": self.actor_optim.state_dict(),
            "critic_optim": self.critic_optim.state_dict(),
            "ou": self.ou.state_dict(),
            "n_updates": self._n_updates,
            **({} if self._ema is None else {"policy_ema": {k: v.clone() for k, v in self._ema.items()}}),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved."""
        self.loss.load_state_dict(state["loss"])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.ou.load_state_dict(state["ou"])
        self._n_updates = int(state.get("n_updates", 0))
        if self._ema is not None:  # a checkpoint without it (saved with the option off): start from the actor
            saved = state.get("policy_ema")
            source = saved if saved is not None else self.actor_net.state_dict()
            with torch.no_grad():
                for k, v in self._ema.items():
                    v.copy_(source[k])

    @property
    def eps(self) -> float:
        """The current OU noise scale."""
        return float(self.ou.eps)

    def anneal_lr(self, frames: int) -> None:
        """Set both optimisers' learning rates for ``frames`` collected frames: linear from the configured
        rates to ``lr_end_fraction`` of them over ``lr_decay_frames`` frames, then constant (nothing
        with ``lr_decay_frames = 0``). A closed form of the frame count, so a resumed run continues it."""
        decay_frames, end = self.lr_decay
        if decay_frames <= 0:
            return
        factor = 1.0 + (end - 1.0) * min(1.0, frames / float(decay_frames))
        for optim in (self.actor_optim, self.critic_optim):
            for group in optim.param_groups:
                group["lr"] = group.setdefault("initial_lr", group["lr"]) * factor

    def anneal_noise(self, frames: int) -> None:
        """Set the OU noise scale for ``frames`` collected frames: linear from ``eps_init`` to
        ``eps_end`` over ``annealing_num_steps`` frames, then constant.

        The closed form of ``OrnsteinUhlenbeckProcessModule.step(frames)``, which loops over the
        frames in Python (24 ms for a 1536-frame batch, measured; 0.4 s for a batch of 1024 vehicles
        x 24 steps).
        """
        ou = self.ou
        frac = min(1.0, frames / float(ou.annealing_num_steps))
        eps = float(ou.eps_init) + (float(ou.eps_end) - float(ou.eps_init)) * frac
        ou.eps.data.fill_(max(float(ou.eps_end), eps) if ou.eps_end <= ou.eps_init else eps)


def _vehicle(cfg: Any) -> Any:
    return load_vehicle(str(cfg.vehicle.name))


def build_env(cfg: Any, seed: int, vehicle: Any = None) -> tuple[EnvBase, LearnerKeys, tuple[str, ...]]:
    """The TorchRL env of ``cfg.agent.system`` on ``cfg.env.backend`` with its keys and agent names.

    * ``env.backend=batched``: :func:`phev_marl.envs.make_torchrl_env`, ``env.num_envs`` vehicles in
      one batched env (one kernel call a step); its keys are those of the wrappers below.
    * ``env.backend=pettingzoo``: the reference path, one vehicle through TorchRL's
      ``PettingZooWrapper`` (``multi``) or ``GymWrapper`` (``single``, ``joint``).

    Transforms: ``InitTracker`` (OU resets at each vehicle's episode start), ``RewardSum`` (episode
    return per agent) and, when ``trainer.max_episode_steps`` is set, ``StepCounter`` (truncation).
    """
    system = cfg.agent.system
    vehicle = vehicle if vehicle is not None else _vehicle(cfg)
    kwargs: dict[str, Any] = dict(options=env_options(cfg), vehicle=vehicle)
    backend = str(cfg.env.backend)
    if system == "multi":
        keys = LearnerKeys(observation=(GROUP, "observation"), action=(GROUP, "action"),
                           reward=(GROUP, "reward"), done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                           episode_reward=(GROUP, "episode_reward"), info_prefix=(GROUP, "info"))
    else:
        keys = LearnerKeys(observation="observation", action="action", reward="reward", done="done",
                           terminated="terminated", episode_reward="episode_reward", info_prefix=())
    if backend == "batched":
        base: EnvBase = make_torchrl_env(system, num_envs=int(cfg.env.num_envs), seed=int(seed),
                                         info_keys=EPISODE_INFO_KEYS, **kwargs)
        agents = base.agents
    elif system == "multi":
        from torchrl.envs.libs.pettingzoo import PettingZooWrapper
        from torchrl.envs.utils import MarlGroupMapType

        base = PettingZooWrapper(multimode_phev_v0.parallel_env(**kwargs),
                                 group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, use_mask=False,
                                 categorical_actions=False, done_on_any=False, seed=int(seed))
        agents = tuple(base.group_map[GROUP])
    elif system in GYM_IDS:
        import gymnasium
        from torchrl.envs import GymWrapper

        base = GymWrapper(gymnasium.make(GYM_IDS[system], **kwargs))
        base.set_info_dict_reader(_float_info_reader(list(EPISODE_INFO_KEYS)))
        base.set_seed(int(seed))
        agents = ("mg1",) if system == "single" else ("joint",)
    else:  # validated earlier
        raise ValueError(f"agent.system must be one of ['multi', 'single', 'joint'], got {system!r}.")
    env = TransformedEnv(base, InitTracker())
    if cfg.trainer.max_episode_steps is not None:
        env.append_transform(StepCounter(max_steps=int(cfg.trainer.max_episode_steps)))
    reset_key = (GROUP, "_reset") if system == "multi" else "_reset"
    env.append_transform(RewardSum(in_keys=[keys.reward], out_keys=[keys.episode_reward], reset_keys=[reset_key]))
    return env, keys, agents


def build_learner(cfg: Any, seed: int | None = None, vehicle: Any = None) -> Learner:
    """Build the learner that ``cfg`` describes (a composed, validated config).

    Args:
        cfg: the training config (``DictConfig`` of :class:`~phev_marl.train.config.TrainConfig`).
        seed: env seed; ``cfg.seed`` if None. Torch's global RNG must be seeded by the caller before
            this call (it initialises the networks).
        vehicle: a prebuilt :class:`~phev_marl.sim.Vehicle`, else ``cfg.vehicle.name`` is loaded.
    """
    a = cfg.agent
    seed = int(cfg.seed if seed is None else seed)
    env, keys, agents = build_env(cfg, seed, vehicle)
    system = str(a.system)
    act = _ACTIVATIONS[str(a.activation)]
    action_spec = env.full_action_spec_unbatched[keys.action]
    obs_dim = int(env.full_observation_spec_unbatched[keys.observation].shape[-1])
    act_dim = int(action_spec.shape[-1])
    n_agents = len(agents)

    if system == "multi":
        # GroupedMLP, not torchrl's MultiAgentMLP: the same layout, one baddbmm per layer instead of a
        # vmap with parameter swapping on every call (1.5-1.8x cheaper updates, 3x cheaper actor
        # forward; benchmarks/bench_update.py, phev_marl/train/nets.py).
        actor_net: nn.Module = GroupedMLP(
            n_agent_inputs=obs_dim, n_agent_outputs=act_dim, n_agents=n_agents, centralized=False,
            share_params=False, depth=int(a.actor_depth), num_cells=int(a.actor_cells), activation_class=act)
        critic_net: nn.Module = GroupedMLP(
            n_agent_inputs=obs_dim + act_dim, n_agent_outputs=1, n_agents=n_agents,
            centralized=(a.critic == "centralised"), share_params=False, depth=int(a.critic_depth),
            num_cells=int(a.critic_cells), activation_class=act)
        value_key: Any = (GROUP, "state_action_value")
        param_key: Any = (GROUP, "param")
    else:
        actor_net = MLP(in_features=obs_dim, out_features=act_dim, depth=int(a.actor_depth),
                        num_cells=int(a.actor_cells), activation_class=act)
        critic_net = MLP(in_features=obs_dim + act_dim, out_features=1, depth=int(a.critic_depth),
                         num_cells=int(a.critic_cells), activation_class=act)
        value_key, param_key = "state_action_value", "param"

    # The deterministic actor: tanh squashed to the action bounds, low + (high - low) * (tanh + 1) / 2
    # (TorchRL's TanhModule; TanhDelta's distribution wrapper cost 0.7 ms an update and 3x the
    # collection forward, benchmarks/bench_update.py).
    policy = TensorDictSequential(
        TensorDictModule(actor_net, in_keys=[keys.observation], out_keys=[param_key]),
        TanhModule(in_keys=[param_key], out_keys=[keys.action], spec=action_spec))
    n = a.noise
    ou = OrnsteinUhlenbeckProcessModule(
        spec=env.full_action_spec_unbatched.clone(), eps_init=float(n.eps_init), eps_end=float(n.eps_end),
        annealing_num_steps=int(n.annealing_frames), theta=float(n.theta), mu=float(n.mu),
        sigma=float(n.sigma), dt=float(n.dt), action_key=keys.action, is_init_key="is_init")
    exploration = TensorDictSequential(policy, ou)
    # The critic's nets concatenate [observation, action] themselves (MLP and GroupedMLP take several inputs).
    critic = TensorDictModule(critic_net, in_keys=[keys.observation, keys.action], out_keys=[value_key])
    algorithm = str(a.algorithm)
    if algorithm == "td3":
        loss: DDPGLoss | TD3Loss = TD3Loss(
            actor_network=policy, qvalue_network=critic, action_spec=action_spec, num_qvalue_nets=2,
            policy_noise=float(a.td3.policy_noise), noise_clip=float(a.td3.noise_clip), loss_function="l2",
            delay_actor=True, delay_qvalue=True)
        loss.set_keys(state_action_value=value_key, reward=keys.reward, done=keys.done, terminated=keys.terminated,
                      action=keys.action, priority=(GROUP, "td_error") if system == "multi" else "td_error")
        critic_params = loss.qvalue_network_params
    else:
        loss = DDPGLoss(actor_network=policy, value_network=critic, delay_actor=True, delay_value=True,
                        loss_function="l2")
        loss.set_keys(state_action_value=value_key, reward=keys.reward, done=keys.done, terminated=keys.terminated)
        critic_params = loss.value_network_params
    loss.make_value_estimator(ValueEstimators.TD0, gamma=float(a.gamma))
    target_updater = ForeachSoftUpdate(loss, tau=float(a.tau))
    # fused Adam: one kernel for all parameters (0.4-0.6 ms an update less, benchmarks/bench_update.py).
    actor_optim = torch.optim.Adam(list(loss.actor_network_params.flatten_keys().values()), lr=float(a.actor_lr),
                                   weight_decay=float(a.weight_decay), fused=True)
    critic_optim = torch.optim.Adam(list(critic_params.flatten_keys().values()), lr=float(a.critic_lr),
                                    weight_decay=float(a.weight_decay), fused=True)
    policy_delay = int(a.td3.policy_delay) if algorithm == "td3" else 1
    return Learner(system=system, agents=agents, env=env, policy=policy, exploration=exploration, ou=ou,
                   critic=critic, loss=loss, target_updater=target_updater, actor_optim=actor_optim,
                   critic_optim=critic_optim, keys=keys, env_options=env_options(cfg), actor_net=actor_net,
                   algorithm=algorithm, policy_delay=policy_delay, preact_penalty=float(a.preact_penalty),
                   preact_bound=float(a.preact_bound), actor_warmup_updates=int(a.actor_warmup_updates),
                   lr_decay=(int(a.lr_decay_frames), float(a.lr_end_fraction)),
                   policy_ema_tau=float(a.policy_ema_tau))
