"""Configuration schemas of the trainer, their one ``ConfigStore`` registration, and validation.

The Hydra tree in ``conf/`` (installed as the package ``phev_marl.hydra_conf``) mirrors these
dataclasses: ``conf/config.yaml`` picks one option of each group (``env``, ``vehicle``, ``agent``,
``trainer``, ``logger``, ``experiment``), and every group file starts with
``defaults: [<schema>, _self_]`` so that Hydra type-checks it against the schema below. Types are
checked by OmegaConf when the config is composed (``env.relevance_ratio=abc`` fails there, naming
the key); :func:`validate` checks values and cross-field rules before any work starts.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.structured(TrainConfig)
    >>> validate(cfg)  # the defaults are valid
    >>> cfg.agent.actor_lr = -1.0
    >>> validate(cfg)
    Traceback (most recent call last):
    ...
    phev_marl.train.config.ConfigError: agent.actor_lr must be a finite number > 0, got -1.0; ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import DictConfig, ListConfig, OmegaConf

__all__ = [
    "AgentConfig",
    "ConfigError",
    "EnvConfig",
    "LoggerConfig",
    "NoiseConfig",
    "TrainConfig",
    "TrainerConfig",
    "VehicleConfig",
    "register_configs",
    "validate",
    "SYSTEMS",
    "CRITICS",
    "UPDATE_SCHEDULES",
    "BACKENDS",
    "MAX_DEPTH",
]

SYSTEMS: tuple[str, ...] = ("multi", "single", "joint")
"""Learner kinds: two DDPG agents (``multimode_phev_v0``), one agent on MG1 (``Single-v0``), one agent
on both machines (``Joint-v0``)."""

CRITICS: tuple[str, ...] = ("independent", "centralised")
"""Multi-agent critics: IDDPG (each critic sees its own observation and action, the paper) or MADDPG
(each critic sees every agent's observation and action)."""

BACKENDS: tuple[str, ...] = ("batched", "pettingzoo")
"""``batched``: ``env.num_envs`` vehicles in one native TorchRL env (:func:`phev_marl.envs.make_torchrl_env`);
``pettingzoo``: one vehicle through TorchRL's ``PettingZooWrapper`` / ``GymWrapper`` (the reference path)."""

UPDATE_SCHEDULES: tuple[str, ...] = ("step", "episode")
"""``step``: gradient updates after every collected batch; ``episode``: the paper's outer loop, all
updates of an episode once it ends."""

ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "elu", "leaky_relu")
"""Hidden-layer activations of the actor and critic MLPs."""

MAX_DEPTH: int = 7
"""Largest actor or critic depth accepted (the paper studies critic depths 2-7)."""

class ConfigError(ValueError):
    """A config value is wrong; the message names the key, what was expected and how to fix it."""


# -- schemas -------------------------------------------------------------------------------------


@dataclass
class EnvConfig:
    """The environment (``multimode_phev_v0`` or the Gymnasium ids), see ``docs/configs.md``."""

    cycle: str = "learning"  # training cycle: learning (reshuffled), learning_fixed, a shipped name or a CSV path
    initial_soc: float = 0.28  # SoC at the start of each training episode, 1
    initial_soc_range: Optional[list[float]] = None  # [low, high]: each episode's SoC drawn uniformly; overrides initial_soc
    relevance_ratio: float = 0.2  # R_rel of eq. 24, in [0, 1]
    alpha: float = 0.1  # reward scale of power losses, 1/kW
    beta_low: float = 300.0  # SoC-deficit weight of eq. 23 below soc_ref, 1 (calibration: docs/env.md)
    beta_high: float = 100.0  # SoC-surplus weight above soc_ref, 1 (0 = the paper's eq. 23)
    soc_ref: Optional[float] = None  # SoC target of eq. 22-23, 1; null = the episode's initial SoC
    observation: list[str] = field(default_factory=lambda: ["t_dem", "soc", "speed", "accel"])  # features; paper: [t_dem, soc]
    reward_includes_motor_losses: bool = False  # add MG1/MG2 and brake losses to P_loss
    soc_shaping: float = 0.99  # discount of the potential-based SoC shaping, 1; 0 = off (docs/env.md)
    mg1_start_threshold: float = 0.1  # MG1 load fraction that starts a stopped engine (hysteresis; 0.02 = none)
    mg1_min_load: float = 0.2  # MG1's generating command is min_load + (1 - min_load) * g, 1 (0 = g)
    mg1_start_cost: bool = False  # mg1's local reward also pays the engine start's fuel (multi only)
    backend: str = "batched"  # batched (N vehicles in one TorchRL env) | pettingzoo (the reference path, one vehicle)
    num_envs: int = 64  # vehicles of the batched backend (1 for pettingzoo)


@dataclass
class VehicleConfig:
    """The vehicle: a shipped name (``envs/vehicles/<name>.toml``) or a path to a TOML file."""

    name: str = "immd_phev"


@dataclass
class NoiseConfig:
    """Ornstein-Uhlenbeck exploration noise (eq. 17), per agent and independent across agents.

    ``dx = theta * (mu - x) * dt + sigma * sqrt(dt) * N(0, 1)`` every step, reset at each episode
    start; the noise added to the action is ``eps * x``, with ``eps`` annealed linearly from
    ``eps_init`` to ``eps_end`` over ``annealing_frames`` collected frames.
    """

    theta: float = 1e-4  # mean-reversion rate ("beta" in the paper's Table 4, Group 3.1), 1/s
    sigma: float = 0.2  # diffusion ("sigma" in Table 4, Group 3.1), 1/sqrt(s)
    dt: float = 0.01  # OU integration step per env step, s; per-step std ~ sigma*sqrt(dt) (TorchRL default)
    mu: float = 0.0  # mean the process reverts to, 1
    eps_init: float = 1.0  # noise scale at the start of training, 1
    eps_end: float = 0.1  # noise scale after annealing_frames, 1
    annealing_frames: int = 500_000  # frames over which eps goes from eps_init to eps_end


@dataclass
class TD3Config:
    """TD3's three fixes over DDPG (Fujimoto, van Hoof and Meger, 2018), with ``agent.algorithm=td3``:
    twin critics (the smaller target Q), target policy smoothing and delayed actor updates."""

    policy_noise: float = 0.2  # std of the Gaussian noise on the target action (action units, [-1, 1] scale)
    noise_clip: float = 0.5  # the target noise is clipped to +-noise_clip
    policy_delay: int = 2  # actor and target updates every k critic updates


ALGORITHMS: tuple[str, ...] = ("ddpg", "td3")
"""``ddpg``: TorchRL's ``DDPGLoss`` (the paper); ``td3``: ``TD3Loss`` with twin critics."""


@dataclass
class AgentConfig:
    """The learner: DDPG networks, optimisers, targets, replay and noise (paper Table 2)."""

    system: str = "multi"  # multi | single | joint
    algorithm: str = "ddpg"  # ddpg (the paper) | td3 (twin critics, target smoothing, delayed actor)
    critic: str = "independent"  # multi only: independent (IDDPG, the paper) | centralised (MADDPG)
    actor_depth: int = 3  # hidden layers of each actor MLP
    actor_cells: int = 64  # units per hidden layer of each actor
    critic_depth: int = 3  # hidden layers of each critic MLP (paper Group 1.2 = 3)
    critic_cells: int = 64  # units per hidden layer of each critic
    activation: str = "relu"  # relu | tanh | elu | leaky_relu
    actor_lr: float = 3e-4  # Adam learning rate of the actors, 1 (paper Group 2.3: 1e-4)
    critic_lr: float = 1e-3  # Adam learning rate of the critics (Group 2.3), 1
    weight_decay: float = 1e-4  # L2 regularisation of both networks (Table 2), 1
    gamma: float = 0.99  # discount factor per 1 s step
    tau: float = 0.005  # soft target update: theta' <- tau*theta + (1-tau)*theta'
    batch_size: int = 1024  # minibatch size, transitions (paper: 64)
    buffer_size: int = 1_000_000  # replay buffer capacity, transitions (paper: 1e5)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    td3: TD3Config = field(default_factory=TD3Config)


@dataclass
class TrainerConfig:
    """The training loop: episodes, update schedule, evaluation, checkpoints."""

    episodes: int = 640  # training episodes (one learning cycle each; the batched backend runs env.num_envs at once)
    max_episode_steps: Optional[int] = None  # truncate episodes after this many steps; null = the whole cycle
    frames_per_batch: int = 1536  # frames (vehicles x steps) collected between two rounds of updates
    update_schedule: str = "step"  # step (updates after every batch) | episode (the paper's outer loop)
    updates_per_frame: float = 0.5  # gradient updates per collected frame, 1 (when updates_per_batch is null)
    updates_per_batch: Optional[int] = 24  # gradient updates per collected batch; null = updates_per_frame
    learning_starts: int = 5000  # frames collected before the first update
    init_random_frames: int = 0  # frames of uniformly random actions at the start
    eval_every: int = 64  # validate every k episodes (and before training and at the end); keeps the best; 0 = only those
    validation_cycles: list[str] = field(default_factory=lambda: [
        "learning_fixed", "learning[3,2,1,0]", "learning[1,3,0,2]"])  # selection cycles (training distribution)
    validation_socs: list[float] = field(default_factory=lambda: [0.25, 0.28, 0.3])  # initial SoCs of the validation, 1
    eval_cycles: list[str] = field(default_factory=lambda: ["udds", "wltc"])  # test cycles: before training and at the end
    eval_initial_soc: Optional[float] = None  # SoC at the start of each evaluation, 1; null = env.initial_soc
    checkpoint_every: int = 1  # save a checkpoint every k episodes (and at the end)
    save_replay_buffer: bool = False  # also save the replay buffer (large) so resume keeps it
    resume: bool = False  # continue from the checkpoint in the run dir (hydra.run.dir=<old run>)
    num_threads: int = 1  # torch CPU threads
    progress: bool = True  # tqdm progress bar
    convergence_window: int = 5  # moving-average window of the convergence criterion, episodes
    convergence_band: float = 0.05  # relative band around the final moving average (>= 3 SE), 1
    compare_baselines: bool = True  # print the rule-based and DP results beside the learned ones at the end


@dataclass
class LoggerConfig:
    """TensorBoard logging through TorchRL's ``TensorboardLogger``."""

    backend: str = "tensorboard"  # tensorboard | none
    log_dir: str = "tb"  # sub-folder of the run dir holding the event files
    figures: bool = True  # SoC trace and engine operating points at each evaluation
    hparams: bool = True  # the flattened config as TensorBoard hparams


@dataclass
class TrainConfig:
    """The whole training config (``conf/config.yaml``)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0  # seeds torch, numpy and the environment
    run_name: str = "train"  # experiment name (sweep folders, TensorBoard run name)


_REGISTERED = False


def register_configs() -> None:
    """Register every schema in Hydra's ``ConfigStore`` (the one place; idempotent).

    Group files refer to them in their defaults list: ``env/<option>.yaml`` starts with
    ``defaults: [env_schema, _self_]``, and ``config.yaml`` with ``train_schema``.
    """
    global _REGISTERED
    if _REGISTERED:
        return
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="env", name="env_schema", node=EnvConfig)
    cs.store(group="vehicle", name="vehicle_schema", node=VehicleConfig)
    cs.store(group="agent", name="agent_schema", node=AgentConfig)
    cs.store(group="trainer", name="trainer_schema", node=TrainerConfig)
    cs.store(group="logger", name="logger_schema", node=LoggerConfig)
    _REGISTERED = True


# -- validation ----------------------------------------------------------------------------------


def _get(cfg: Any, key: str) -> Any:
    node = cfg
    for part in key.split("."):
        node = node[part] if isinstance(node, (DictConfig, dict)) else getattr(node, part)
    return node


def _number(cfg: Any, key: str, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, hint: str = "") -> float:
    value = _get(cfg, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {value!r}; {hint or 'set it to a number'}.")
    v = float(value)
    ok = math.isfinite(v)
    if ok and low is not None:
        ok = v > low if low_open else v >= low
    if ok and high is not None:
        ok = v <= high
    if not ok:
        if low is not None and high is not None:
            want = f"in {'(' if low_open else '['}{low:g}, {high:g}]"
        elif low is not None:
            want = f"{'>' if low_open else '>='} {low:g}"
        else:
            want = f"<= {high:g}"
        raise ConfigError(f"{key} must be a finite number {want}, got {value!r}; {hint or 'fix the override'}.")
    return v


def _integer(cfg: Any, key: str, *, low: int, high: int | None = None, hint: str = "") -> int:
    value = _get(cfg, key)
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        want = f"an integer in [{low}, {high}]" if high is not None else f"an integer >= {low}"
        raise ConfigError(f"{key} must be {want}, got {value!r}; {hint or 'fix the override'}.")
    return int(value)


def _choice(cfg: Any, key: str, choices: tuple[str, ...]) -> str:
    value = _get(cfg, key)
    if value not in choices:
        raise ConfigError(f"{key} must be one of {list(choices)}, got {value!r}; e.g. {key}={choices[0]}.")
    return str(value)


def _known_cycle(key: str, name: Any) -> None:
    from phev_marl import cycles as _cycles

    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} must be a cycle name, got {name!r}.")
    try:
        _cycles.load(name)  # cached for shipped names; the learning cycle by name; parses a CSV path
    except (ValueError, OSError) as exc:
        names = list(_cycles.available()) + list(_cycles.LEARNING_NAMES)
        raise ConfigError(f"{key}: unknown cycle {name!r}; choose one of {names} or give the path of a "
                          f"valid CSV file ({exc}).") from None


def validate(cfg: DictConfig | TrainConfig) -> None:
    """Check every value of a composed training config before any work starts.

    Args:
        cfg: The composed config (a ``DictConfig`` of :class:`TrainConfig`, or the dataclass).

    Raises:
        ConfigError: (a ``ValueError``) for the first bad value; the message starts with the dotted
            key, says what was expected and how to fix it.
    """
    # env
    _known_cycle("env.cycle", _get(cfg, "env.cycle"))
    _number(cfg, "env.initial_soc", low=0.0, high=1.0, low_open=True, hint="e.g. env.initial_soc=0.28")
    _number(cfg, "env.relevance_ratio", low=0.0, high=1.0, hint="the paper sweeps 0, 0.2, ..., 0.8")
    _number(cfg, "env.alpha", low=0.0, low_open=True)
    _number(cfg, "env.beta_low", low=0.0)
    _number(cfg, "env.beta_high", low=0.0, hint="0 = the paper's eq. 23")
    _number(cfg, "env.mg1_start_threshold", low=0.02, high=0.5, hint="0.02 = no hysteresis (docs/env.md)")
    _number(cfg, "env.mg1_min_load", low=0.0, high=0.9, hint="0 = the load fraction itself (docs/env.md)")
    if _get(cfg, "env.soc_ref") is not None:
        _number(cfg, "env.soc_ref", low=0.0, high=1.0, low_open=True, hint="or null for the initial SoC")
    rng = _get(cfg, "env.initial_soc_range")
    if rng is not None:
        if not isinstance(rng, (list, tuple, ListConfig)) or len(rng) != 2:
            raise ConfigError(f"env.initial_soc_range must be null or [low, high], got {rng!r}; e.g. "
                              "env.initial_soc_range=[0.25,0.35].")
        lo, hi = (_number({"v": x}, "v") for x in rng)
        if not lo <= hi:
            raise ConfigError(f"env.initial_soc_range must have low <= high, got {list(rng)}.")
    backend = _choice(cfg, "env.backend", BACKENDS)
    num_envs = _integer(cfg, "env.num_envs", low=1, hint="e.g. env.num_envs=64")
    if backend == "pettingzoo" and num_envs != 1:
        raise ConfigError(f"env.num_envs={num_envs} needs env.backend=batched (the pettingzoo backend drives one "
                          "vehicle); set env.num_envs=1 or env.backend=batched.")
    obs = _get(cfg, "env.observation")
    if not isinstance(obs, (list, tuple, ListConfig)) or len(obs) == 0:
        raise ConfigError(f"env.observation must be a non-empty list of features, got {obs!r}; e.g. [t_dem,soc].")
    # vehicle
    name = _get(cfg, "vehicle.name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"vehicle.name must be a shipped vehicle name or a TOML path, got {name!r}.")
    if Path(name).suffix == ".toml":
        if not Path(name).is_file():
            raise ConfigError(f"vehicle.name: the file {name!r} does not exist; give an existing TOML file.")
    else:
        from phev_marl.sim.vehicle import available_vehicles

        if name not in available_vehicles():
            raise ConfigError(f"vehicle.name: unknown vehicle {name!r}; choose one of {available_vehicles()} "
                              "or give the path of a .toml file.")
    # agent
    system = _choice(cfg, "agent.system", SYSTEMS)
    _choice(cfg, "agent.critic", CRITICS)
    _choice(cfg, "agent.algorithm", ALGORITHMS)
    _number(cfg, "agent.td3.policy_noise", low=0.0, high=1.0)
    _number(cfg, "agent.td3.noise_clip", low=0.0, high=1.0)
    _integer(cfg, "agent.td3.policy_delay", low=1, high=100)
    if system != "multi" and _get(cfg, "agent.critic") == "centralised":
        raise ConfigError(f"agent.critic=centralised needs agent.system=multi (got agent.system={system}); "
                          "a single-agent critic always sees the whole action.")
    _integer(cfg, "agent.actor_depth", low=1, high=MAX_DEPTH, hint="the paper uses a 3-layer actor")
    _integer(cfg, "agent.critic_depth", low=1, high=MAX_DEPTH, hint="the paper studies depths 2 to 7")
    _integer(cfg, "agent.actor_cells", low=1)
    _integer(cfg, "agent.critic_cells", low=1)
    _choice(cfg, "agent.activation", ACTIVATIONS)
    _number(cfg, "agent.actor_lr", low=0.0, low_open=True, hint="e.g. agent.actor_lr=1e-4")
    _number(cfg, "agent.critic_lr", low=0.0, low_open=True, hint="e.g. agent.critic_lr=1e-3")
    _number(cfg, "agent.weight_decay", low=0.0)
    _number(cfg, "agent.gamma", low=0.0, high=1.0)
    _number(cfg, "agent.tau", low=0.0, high=1.0, low_open=True)
    batch = _integer(cfg, "agent.batch_size", low=1)
    buffer = _integer(cfg, "agent.buffer_size", low=1)
    if buffer < batch:
        raise ConfigError(f"agent.buffer_size ({buffer}) must be >= agent.batch_size ({batch}).")
    _number(cfg, "agent.noise.theta", low=0.0)
    _number(cfg, "agent.noise.sigma", low=0.0)
    _number(cfg, "agent.noise.dt", low=0.0, low_open=True)
    _number(cfg, "agent.noise.mu", low=-1.0, high=1.0)
    _number(cfg, "agent.noise.eps_init", low=0.0)
    _number(cfg, "agent.noise.eps_end", low=0.0)
    _integer(cfg, "agent.noise.annealing_frames", low=1)
    # trainer
    _integer(cfg, "trainer.episodes", low=1)
    if _get(cfg, "trainer.max_episode_steps") is not None:
        _integer(cfg, "trainer.max_episode_steps", low=1, hint="or null for the whole cycle")
    fpb = _integer(cfg, "trainer.frames_per_batch", low=1)
    if fpb % num_envs:
        raise ConfigError(f"trainer.frames_per_batch ({fpb}) must be a multiple of env.num_envs ({num_envs}): each "
                          f"batch holds the same number of steps of every vehicle; e.g. "
                          f"trainer.frames_per_batch={num_envs * max(1, fpb // num_envs)}.")
    if _get(cfg, "trainer.updates_per_batch") is not None:
        _integer(cfg, "trainer.updates_per_batch", low=0, hint="or null to use trainer.updates_per_frame")
    _choice(cfg, "trainer.update_schedule", UPDATE_SCHEDULES)
    _number(cfg, "trainer.updates_per_frame", low=0.0)
    _integer(cfg, "trainer.learning_starts", low=0)
    _integer(cfg, "trainer.init_random_frames", low=0)
    _integer(cfg, "trainer.eval_every", low=0)
    vc = _get(cfg, "trainer.validation_cycles")
    if not isinstance(vc, (list, tuple, ListConfig)) or not vc:
        raise ConfigError(f"trainer.validation_cycles must be a non-empty list of cycle names, got {vc!r}; e.g. "
                          "[learning_fixed].")
    for i, c in enumerate(vc):
        _known_cycle(f"trainer.validation_cycles[{i}]", c)
        if str(c).lower() in ("udds", "wltc", "wltc_class3b", "wltp"):
            raise ConfigError(f"trainer.validation_cycles[{i}]={c!r} is a test cycle of Table 8: selecting the "
                              "policy on it would report a tuned result; validate on the training distribution "
                              "(e.g. [learning_fixed]).")
    vs = _get(cfg, "trainer.validation_socs")
    if not isinstance(vs, (list, tuple, ListConfig)) or not vs:
        raise ConfigError(f"trainer.validation_socs must be a non-empty list of SoCs, got {vs!r}; e.g. [0.25,0.28,0.3].")
    for i, x in enumerate(vs):
        _number({"v": x}, "v", low=0.0, high=1.0, low_open=True,
                hint=f"trainer.validation_socs[{i}] is an initial SoC such as 0.28")
    cyc = _get(cfg, "trainer.eval_cycles")
    if not isinstance(cyc, (list, tuple, ListConfig)):
        raise ConfigError(f"trainer.eval_cycles must be a list of cycle names, got {cyc!r}; e.g. [udds,wltc].")
    for i, c in enumerate(cyc):
        _known_cycle(f"trainer.eval_cycles[{i}]", c)
    if _get(cfg, "trainer.eval_initial_soc") is not None:
        _number(cfg, "trainer.eval_initial_soc", low=0.0, high=1.0, low_open=True)
    _integer(cfg, "trainer.checkpoint_every", low=1)
    _integer(cfg, "trainer.num_threads", low=1)
    _integer(cfg, "trainer.convergence_window", low=1)
    _number(cfg, "trainer.convergence_band", low=0.0, low_open=True)
    # logger
    _choice(cfg, "logger.backend", ("tensorboard", "none"))
    # top level
    _integer(cfg, "seed", low=0, hint="seeds are non-negative integers")


def to_container(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config as plain Python containers (no Hydra node)."""
    out = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(out, dict)
    out.pop("hydra", None)
    return out  # type: ignore[return-value]


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten a nested dict to dotted keys with TensorBoard-friendly leaves (lists become strings).

    Example:
        >>> flatten({"a": {"b": 1, "c": [1, 2]}, "d": None})
        {'a.b': 1, 'a.c': '[1, 2]', 'd': 'None'}
    """
    flat: dict[str, Any] = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        elif isinstance(value, (bool, int, float, str)):
            flat[name] = value
        else:
            flat[name] = str(value)
    return flat
