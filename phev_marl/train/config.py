"""Configuration schemas of the trainer, their one ``ConfigStore`` registration, and validation.

The Hydra tree in ``conf/`` (installed as the package ``phev_marl.hydra_conf``) mirrors these
dataclasses: ``conf/config.yaml`` picks one option of each group (``env``, ``vehicle``, ``agent``,
``trainer``, ``logger``, ``experiment``), and every group file starts with
``defaults: [<schema>, _self_]`` so that Hydra type-checks it against the schema below. Types are
checked by OmegaConf when the config is composed (``env.relevance_ratio=abc`` fails there, naming
the key); :func:`validate` checks values and cross-field rules before any work starts.

The schemas hold types and the rule of each value (``checked(Number(low=0.0))``: the field's metadata,
:mod:`phev_marl.train.checks`; every value ``MISSING``); the values live once, in the YAML files,
and :func:`default_config` composes them outside ``phev-marl train``.

Example:
    >>> cfg = default_config()
    >>> validate(cfg)  # the defaults are valid
    >>> cfg.agent.actor_lr = -1.0
    >>> validate(cfg)
    Traceback (most recent call last):
    ...
    phev_marl.train.checks.ConfigError: agent.actor_lr must be > 0.0, got -1.0; ...
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import importlib.util
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from hydra import compose, initialize_config_dir, initialize_config_module
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf

from phev_marl._validate import choice, integer
from phev_marl.envs.core import check_env_arguments
from phev_marl.envs.observation import OBSERVATION_FEATURES
from phev_marl.envs.options import MULTI_ONLY_OPTIONS, OPTION_NAMES, EnvArgumentError, EnvOptions
from phev_marl.sim.vehicle import available_vehicles
from phev_marl.train.checks import (Choice, ConfigError, Context, CycleName, Integer, ListOf, Number, Soc, Threads,
                                    check_cycle_name, check_fields, check_known_keys, check_override_types,
                                    checked, get)

__all__ = [
    "AgentConfig",
    "ConfigError",
    "EnvConfig",
    "LoggerConfig",
    "NoiseConfig",
    "TrainConfig",
    "TrainerConfig",
    "VehicleConfig",
    "check_cycle_name",
    "default_config",
    "env_options",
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

MAX_LR: float = 1.0
"""Largest learning rate accepted (Adam steps of that size already destroy a network)."""

MAX_DEPTH: int = 7
"""Largest actor or critic depth accepted (the paper studies critic depths 2-7)."""

# -- schemas -------------------------------------------------------------------------------------


TRAINER_ENV_KEYS: dict[str, tuple[Any, Any, str]] = {
    "backend": (str, "batched", "batched (env.num_envs vehicles in one TorchRL env) | pettingzoo (one vehicle "
                "through PettingZooWrapper, the reference path)"),
    "num_envs": (int, 64, "vehicles of the batched backend (1 for pettingzoo)"),
}
"""The ``env`` group's keys that are the trainer's, not the env's: (type, default, meaning)."""


def _env_config_class(name: str, options: EnvOptions) -> type:
    """A structured-config dataclass of the ``env`` group: every field of
    :class:`~phev_marl.envs.options.EnvOptions` (the type its metadata names, ``options``' value as
    the default) and :data:`TRAINER_ENV_KEYS`. The env's options and defaults are written once, in
    ``EnvOptions``; this is generated from it."""
    def default(value: Any, doc: str) -> Any:
        value = list(value) if isinstance(value, tuple) else value
        if isinstance(value, list):
            return field(default_factory=lambda: list(value), metadata={"doc": doc})
        return field(default=value, metadata={"doc": doc})

    values = options.to_dict()
    fields = [(f.name, f.metadata["hydra_type"], default(values[f.name], f.metadata["doc"] + (
               f" [{f.metadata['unit']}]" if f.metadata["unit"] != "-" else ""))) for f in dataclasses.fields(EnvOptions)]
    fields += [(key, typ, default(value, doc)) for key, (typ, value, doc) in TRAINER_ENV_KEYS.items()]
    cls = dataclasses.make_dataclass(name, fields)
    cls.__doc__ = ("The environment group (env.<key>=...): the fields of phev_marl.envs.EnvOptions, with its "
                   "defaults, and the trainer's env keys (backend, num_envs); docs/configs.md.")
    cls.__module__ = __name__
    return cls


EnvConfig = _env_config_class("EnvConfig", EnvOptions())
"""The ``env`` group's schema, with the default env's values (``conf/env/multimode_phev.yaml`` adds nothing)."""


@dataclass
class VehicleConfig:
    """The vehicle: a shipped name (``envs/vehicles/<name>.toml``) or a path to a TOML file."""

    name: str = MISSING


@dataclass
class NoiseConfig:
    """Ornstein-Uhlenbeck exploration noise (eq. 17), per agent and independent across agents.

    ``dx = theta * (mu - x) * dt + sigma * sqrt(dt) * N(0, 1)`` every step, reset at each episode
    start; the noise added to the action is ``eps * x``, with ``eps`` annealed linearly from
    ``eps_init`` to ``eps_end`` over ``annealing_frames`` collected frames.
    """

    theta: float = checked(Number(low=0.0))  # mean-reversion rate ("beta" in the paper's Table 4, Group 3.1), 1/s
    sigma: float = checked(Number(low=0.0))  # diffusion ("sigma" in Table 4, Group 3.1), 1/sqrt(s)
    # OU integration step per env step, s; per-step std ~ sigma*sqrt(dt) (TorchRL default)
    dt: float = checked(Number(low=0.0, low_open=True))
    mu: float = checked(Number(low=-1.0, high=1.0))  # mean the process reverts to, 1
    eps_init: float = checked(Number(low=0.0))  # noise scale at the start of training, 1
    eps_end: float = checked(Number(low=0.0))  # noise scale after annealing_frames, 1
    annealing_frames: int = checked(Integer(low=1))  # frames over which eps goes from eps_init to eps_end


@dataclass
class TD3Config:
    """TD3's three fixes over DDPG (Fujimoto, van Hoof and Meger, 2018), with ``agent.algorithm=td3``:
    twin critics (the smaller target Q), target policy smoothing and delayed actor updates."""

    # std of the Gaussian noise on the target action (action units, [-1, 1] scale)
    policy_noise: float = checked(Number(low=0.0, high=1.0))
    noise_clip: float = checked(Number(low=0.0, high=1.0))  # the target noise is clipped to +-noise_clip
    policy_delay: int = checked(Integer(low=1, high=100))  # actor and target updates every k critic updates


ALGORITHMS: tuple[str, ...] = ("ddpg", "td3")
"""``ddpg``: TorchRL's ``DDPGLoss`` (the paper); ``td3``: ``TD3Loss`` with twin critics."""


_LR_HINT = "Adam learning rates above 1 diverge at once; e.g. "


@dataclass
class AgentConfig:
    """The learner: DDPG networks, optimisers, targets, replay and noise (paper Table 2)."""

    system: str = checked(Choice(SYSTEMS))  # multi | single | joint
    # ddpg (the paper) | td3 (twin critics, target smoothing, delayed actor)
    algorithm: str = checked(Choice(ALGORITHMS))
    critic: str = checked(Choice(CRITICS))  # multi only: independent (IDDPG, the paper) | centralised (MADDPG)
    # hidden layers of each actor MLP
    actor_depth: int = checked(Integer(low=1, high=MAX_DEPTH, hint="the paper uses a 3-layer actor"))
    actor_cells: int = checked(Integer(low=1))  # units per hidden layer of each actor
    # hidden layers of each critic MLP (paper Group 1.2 = 3)
    critic_depth: int = checked(Integer(low=1, high=MAX_DEPTH, hint="the paper studies depths 2 to 7"))
    critic_cells: int = checked(Integer(low=1))  # units per hidden layer of each critic
    activation: str = checked(Choice(ACTIVATIONS))  # relu | tanh | elu | leaky_relu
    # Adam learning rate of the actors, 1 (paper Group 2.3: 1e-4)
    actor_lr: float = checked(Number(low=0.0, high=MAX_LR, low_open=True, hint=_LR_HINT + "agent.actor_lr=1e-4"))
    # Adam learning rate of the critics (Group 2.3), 1
    critic_lr: float = checked(Number(low=0.0, high=MAX_LR, low_open=True, hint=_LR_HINT + "agent.critic_lr=1e-3"))
    weight_decay: float = checked(Number(low=0.0))  # L2 regularisation of both networks (Table 2), 1
    # frames over which both learning rates fall linearly to lr_end_fraction of their value; 0 = constant
    lr_decay_frames: int = checked(Integer(low=0, hint="0 = constant learning rates"))
    lr_end_fraction: float = checked(Number(low=0.0, high=1.0))  # the learning rates' fraction after lr_decay_frames, 1
    # weight of the actor's pre-tanh hinge penalty, 1 (0 = off, the paper)
    preact_penalty: float = checked(Number(low=0.0))
    preact_bound: float = checked(Number(low=0.0, low_open=True))  # pre-tanh magnitude the hinge penalty tolerates, 1
    # the first k updates train the critics only (0 = none, the paper)
    actor_warmup_updates: int = checked(Integer(low=0))
    # rate of an exponential moving average of the actor weights that validation scores and the selection keeps (0 = the online actor, the paper)
    policy_ema_tau: float = checked(Number(low=0.0, high=1.0, hint="0 = validate and keep the online actor"))
    gamma: float = checked(Number(low=0.0, high=1.0))  # discount factor per 1 s step
    # soft target update: theta' <- tau*theta + (1-tau)*theta'
    tau: float = checked(Number(low=0.0, high=1.0, low_open=True))
    batch_size: int = checked(Integer(low=1))  # minibatch size, transitions (paper: 64)
    buffer_size: int = checked(Integer(low=1))  # replay buffer capacity, transitions (paper: 1e5)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    td3: TD3Config = field(default_factory=TD3Config)


@dataclass
class TrainerConfig:
    """The training loop: episodes, update schedule, evaluation, checkpoints."""

    # training episodes (one learning cycle each; the batched backend runs env.num_envs at once)
    episodes: int = checked(Integer(low=1))
    # truncate episodes after this many steps; null = the whole cycle
    max_episode_steps: Optional[int] = checked(Integer(low=1, hint="or null for the whole cycle", nullable=True))
    frames_per_batch: int = checked(Integer(low=1))  # frames (vehicles x steps) collected between two rounds of updates
    # step (updates after every batch) | episode (the paper's outer loop)
    update_schedule: str = checked(Choice(UPDATE_SCHEDULES))
    # gradient updates per collected frame, 1 (when updates_per_batch is null)
    updates_per_frame: float = checked(Number(low=0.0))
    # gradient updates per collected batch; null = updates_per_frame
    updates_per_batch: Optional[int] = checked(Integer(low=0, hint="or null to use trainer.updates_per_frame",
                                                       nullable=True))
    learning_starts: int = checked(Integer(low=0))  # frames collected before the first update
    init_random_frames: int = checked(Integer(low=0))  # frames of uniformly random actions at the start
    # validate every k episodes (and before training and at the end); keeps the best; 0 = only those
    eval_every: int = checked(Integer(low=0))
    # also validate every k collected frames, after that batch's updates; 0 = off
    eval_every_frames: int = checked(Integer(low=0, hint="0 = only at episode ends (trainer.eval_every)"))
    # selection cycles (the training distribution, never the test cycles)
    validation_cycles: list[str] = checked(ListOf(CycleName(not_a_test_cycle=True), "cycle names", "[learning_fixed]"))
    # initial SoCs of the validation, 1
    validation_socs: list[float] = checked(ListOf(Soc(), "SoCs", "[0.25,0.28,0.3]"))
    validation_ref_shifts: list[float] = checked(ListOf(
        Number(low=-0.1, high=0.1, hint="a shift of the target off the initial SoC, 1"), "SoC shifts",
        "[0.0] (the env's target only) or [0.0,-0.004,-0.008,-0.012]"))  # targets tried for each validated policy, relative to the initial SoC; the best one is kept with it, 1
    # worst validation SoC error of a policy that counts as charge-sustaining, %
    selection_soc_error_pct: float = checked(Number(low=0.0, high=100.0, low_open=True))
    # test cycles: before training and at the end
    eval_cycles: list[str] = checked(ListOf(CycleName(), "cycle names", "[udds,wltc]"))
    # SoC at the start of each evaluation, 1; null = env.initial_soc
    eval_initial_soc: Optional[float] = checked(Soc(nullable=True))
    checkpoint_every: int = checked(Integer(low=1))  # save a checkpoint every k episodes (and at the end)
    save_replay_buffer: bool = MISSING  # also save the replay buffer (large) so resume keeps it
    resume: bool = MISSING  # continue from the checkpoint in the run dir (hydra.run.dir=<old run>)
    keep_finished: bool = MISSING  # a run dir holding this config's finished run is kept, not trained again
    # CPU threads of torch, numba and numpy's BLAS: an integer >= 1, or auto (2, or 1 in a joblib/submitit_local job or on one core)
    num_threads: Any = checked(Threads())
    progress: bool = MISSING  # tqdm progress bar
    convergence_window: int = checked(Integer(low=1))  # moving-average window of the convergence criterion, episodes
    # relative band around the final moving average (>= 3 SE), 1
    convergence_band: float = checked(Number(low=0.0, low_open=True))
    compare_baselines: bool = MISSING  # print the rule-based and DP results beside the learned ones at the end; log the same-SoC gap to DP


@dataclass
class LoggerConfig:
    """TensorBoard logging through TorchRL's ``TensorboardLogger``."""

    backend: str = checked(Choice(("tensorboard", "none")))  # tensorboard | none
    log_dir: str = MISSING  # sub-folder of the run dir holding the event files
    figures: bool = MISSING  # SoC trace and engine operating points at each evaluation
    hparams: bool = MISSING  # the flattened config as TensorBoard hparams
    per_case_scalars: bool = MISSING  # also each validation case's metrics (val/<cycle>@<soc>/...); off: their means (val/mean/...)


@dataclass
class TrainConfig:
    """The whole training config (``conf/config.yaml``)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    # seeds torch, numpy and the environment
    seed: int = checked(Integer(low=0, high=2**32 - 1, hint="numpy's seeds are integers in [0, 2**32 - 1]"))
    run_name: str = MISSING  # experiment name (sweep folders, TensorBoard run name)


_REGISTERED = False


def register_configs() -> None:
    """Register every schema in Hydra's ``ConfigStore`` (the one place; idempotent).

    Group files refer to them in their defaults list: ``env/<option>.yaml`` starts with
    ``defaults: [/env_schema@_here_, _self_]``, and ``config.yaml`` with ``train_schema``. The group
    schemas are stored at the top level, not in their groups, so that ``--help`` does not offer them
    as options of the group (``agent: agent_schema, iddpg, ...``).
    """
    global _REGISTERED
    if _REGISTERED:
        return

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="env_schema", node=EnvConfig)
    # env=paper: EnvOptions.preset("paper") as plain values (typed by TrainConfig.env when merged)
    cs.store(group="env", name="paper", node={**EnvOptions.preset("paper").to_dict(),
                                              **{key: value for key, (_, value, _) in TRAINER_ENV_KEYS.items()}})
    cs.store(name="vehicle_schema", node=VehicleConfig)
    cs.store(name="agent_schema", node=AgentConfig)
    cs.store(name="trainer_schema", node=TrainerConfig)
    cs.store(name="logger_schema", node=LoggerConfig)
    _register_submitit_folder(cs)
    _REGISTERED = True


def conf_search_path() -> str:
    """Where Hydra finds ``config.yaml``: ``<repo>/conf`` beside the imported ``phev_marl`` (a source
    checkout: its own tree, even where an editable install of another checkout maps
    ``phev_marl.hydra_conf`` elsewhere), else the installed ``phev_marl.hydra_conf``."""

    source = Path(__file__).resolve().parents[2] / "conf"
    if (source / "config.yaml").is_file() and (source.parent / "phev_marl").is_dir():
        return str(source)
    try:
        spec = importlib.util.find_spec("phev_marl.hydra_conf")
    except ModuleNotFoundError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return "pkg://phev_marl.hydra_conf"
    return str(source)


def default_config(overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """The composed training config, as ``phev-marl train [overrides]`` would build it.

    The values live in one place, the YAML files of ``conf/`` (installed as
    ``phev_marl.hydra_conf``); the schemas above hold only types and ``MISSING``. This composes them
    with Hydra's compose API (no run dir, no ``hydra`` node), for code that needs a config outside
    ``phev-marl train``: tests, benchmarks, notebooks.

    Example:
        >>> cfg = default_config(["trainer=smoke", "agent.system=single"])
        >>> cfg.trainer.episodes, cfg.agent.system, cfg.env.initial_soc
        (3, 'single', 0.28)
    """

    register_configs()
    if GlobalHydra.instance().is_initialized():  # inside a Hydra app (or a test's compose context)
        return compose("config", overrides=list(overrides))
    # A copy of the composition, which is the same for the same tree and overrides (about 0.2 s each).
    path = conf_search_path()
    return copy.deepcopy(_composed(path, tuple(str(o) for o in overrides), _tree_stamp(path)))


@functools.lru_cache(maxsize=64)
def _composed(path: str, overrides: tuple[str, ...], stamp: tuple) -> DictConfig:
    """``default_config``'s composition of the tree at ``path`` (``stamp``: the tree's files as they were)."""
    if path.startswith("pkg://"):
        ctx = initialize_config_module(config_module=path[len("pkg://"):], version_base="1.3")
    else:
        ctx = initialize_config_dir(config_dir=path, version_base="1.3")
    with ctx:
        return compose("config", overrides=list(overrides))


def _tree_stamp(path: str) -> tuple:
    """The YAML files of the config tree at ``path`` with their sizes and modification times: an edited
    tree composes anew."""
    if path.startswith("pkg://"):
        spec = importlib.util.find_spec(path[len("pkg://"):])
        root = Path(next(iter(spec.submodule_search_locations))) if spec and spec.submodule_search_locations else None
    else:
        root = Path(path)
    stamp = []
    for f in sorted(root.rglob("*.yaml")) if root is not None else ():
        st = f.stat()
        stamp.append((str(f), st.st_mtime_ns, st.st_size))
    return tuple(stamp)


SUBMITIT_FOLDER = "${hydra.sweep.dir}/.submitit"
"""Where the submitit launchers keep their job files (``conf/hydra/launcher/submitit_*.yaml``): one
folder per sweep, each file named by its job id (``<job id>_<task>_log.out``, ``_submitted.pkl`` ...).
The plugin's default, ``${hydra.sweep.dir}/.submitit/%j``, leaves an empty folder literally named
``%j`` (submitit's local controller creates the unformatted path)."""


def _register_submitit_folder(cs: Any) -> None:
    """The submitit plugin's options as ``submitit_local_schema`` / ``submitit_slurm_schema``
    (top level, so that no group lists them), the schemas of ``conf/hydra/launcher/submitit_*.yaml``.
    Those files take the plugin's option names: the app's config tree comes before the ConfigStore
    in Hydra's search path (re-registering the plugin's own names would not last: Hydra re-runs the
    plugin's module when it scans for plugins)."""
    try:
        from hydra_plugins.hydra_submitit_launcher.config import LocalQueueConf, SlurmQueueConf
    except ImportError:  # the launcher plugin is optional
        return
    # As plain dicts of the plugin's defaults: Hydra's plugin scan re-runs the plugin's module, and a node
    # typed with the first run's class would not merge with the second's ("not a subclass").
    for name, conf in (("submitit_local_schema", LocalQueueConf), ("submitit_slurm_schema", SlurmQueueConf)):
        cs.store(name=name, node=OmegaConf.to_container(OmegaConf.structured(conf)), provider="phev_marl")


# -- validation ----------------------------------------------------------------------------------


_get = get


def _integer(cfg: Any, key: str, *, low: int, high: int | None = None, hint: str = "") -> int:
    return integer(key, _get(cfg, key), low=low, high=high, hint=hint, error=ConfigError)


def _choice(cfg: Any, key: str, choices: tuple[str, ...]) -> str:
    return choice(key, _get(cfg, key), choices, error=ConfigError)


def check_cycle_mix(key: str, value: Any) -> None:
    """ConfigError unless ``value`` is a cycle name (:func:`check_cycle_name`) or a non-empty list of them."""
    if isinstance(value, (list, tuple, ListConfig)):
        if len(value) == 0:
            raise ConfigError(f"{key} is an empty list; give a cycle name or a list of them, e.g. {key}=learning "
                              f"or '{key}=[learning,us06]'.")
        for n, name in enumerate(value):
            check_cycle_name(f"{key}[{n}]", name)
    else:
        check_cycle_name(key, value)


def env_options(cfg: Any) -> EnvOptions:
    """The :class:`~phev_marl.envs.options.EnvOptions` of ``cfg.env`` (the one mapping from the config to
    the env; the trainer's keys ``backend`` and ``num_envs`` are not options). Raises EnvArgumentError."""
    e = cfg.env
    values = {name: e[name] for name in OPTION_NAMES if name in e}
    for key in ("cycle", "observation", "initial_soc_range"):  # lists from the config as plain Python lists
        v = values.get(key)
        if isinstance(v, (list, tuple, ListConfig)):
            values[key] = [str(x) if key != "initial_soc_range" else x for x in v]
    return EnvOptions(**values)


MULTI_ONLY_KEYS: tuple[str, ...] = (*(f"env.{name}" for name in MULTI_ONLY_OPTIONS), "agent.critic")
"""Keys that only the two-agent system reads; overriding them for another system is an error."""
TD3_ONLY_PREFIX = "agent.td3."


def check_overrides(cfg: Any, overrides: Any) -> None:
    """Reject command-line overrides of keys the chosen system or algorithm does not read (they would
    be dropped without a word): ``env.relevance_ratio`` / ``agent.critic`` unless ``agent.system=multi``,
    ``agent.td3.*`` unless ``agent.algorithm=td3``."""
    check_override_types(TrainConfig, [str(ov) for ov in overrides or ()])
    system, algorithm = _get(cfg, "agent.system"), _get(cfg, "agent.algorithm")
    for ov in overrides or ():
        key = str(ov).split("=", 1)[0].lstrip("+~")
        if key in MULTI_ONLY_KEYS and system != "multi":
            raise ConfigError(f"{key} applies only to agent.system=multi (the two agents' hand-shaking); "
                              f"agent.system={system} does not read it: drop {key} or set agent.system=multi.")
        if key.startswith(TD3_ONLY_PREFIX) and algorithm != "td3":
            raise ConfigError(f"{key} applies only to agent.algorithm=td3, got agent.algorithm={algorithm}: drop "
                              f"{key} or set agent.algorithm=td3.")


def validate(cfg: DictConfig | TrainConfig, overrides: Any = None) -> None:
    """Check every value of a composed training config before any work starts.

    Unknown keys first (:func:`~phev_marl.train.checks.check_known_keys`), then the keys the chosen
    system does not read, the env and vehicle (:func:`_check_env`), every other field by the rule its
    schema declares (:func:`~phev_marl.train.checks.check_fields`), and last the rules across fields.

    Args:
        cfg: The composed config (a ``DictConfig`` of :class:`TrainConfig`, or the dataclass).

        overrides: the command line's overrides (Hydra's ``overrides.task``), to reject keys the
            chosen system does not read (:func:`check_overrides`).

    Raises:
        ConfigError: (a ``ValueError``) for the first bad value; the message starts with the dotted
            key, says what was expected and how to fix it.
    """
    check_known_keys(cfg, TrainConfig)
    check_overrides(cfg, overrides)
    battery, num_envs = _check_env(cfg)
    check_fields(cfg, TrainConfig, Context(battery=battery), skip=("env", "vehicle"))
    # the rules across fields
    system = _get(cfg, "agent.system")
    if system != "multi" and _get(cfg, "agent.critic") == "centralised":
        raise ConfigError(f"agent.critic=centralised needs agent.system=multi (got agent.system={system}); "
                          "a single-agent critic always sees the whole action.")
    eps_init, eps_end = _get(cfg, "agent.noise.eps_init"), _get(cfg, "agent.noise.eps_end")
    if eps_end > eps_init:
        raise ConfigError(f"agent.noise.eps_end ({eps_end}) must be <= agent.noise.eps_init ({eps_init}): the noise "
                          "anneals down; lower eps_end or raise eps_init.")
    batch, buffer = _get(cfg, "agent.batch_size"), _get(cfg, "agent.buffer_size")
    if buffer < batch:
        raise ConfigError(f"agent.buffer_size ({buffer}) must be >= agent.batch_size ({batch}).")
    fpb = _get(cfg, "trainer.frames_per_batch")
    if fpb % num_envs:
        raise ConfigError(f"trainer.frames_per_batch ({fpb}) must be a multiple of env.num_envs ({num_envs}): each "
                          f"batch holds the same number of steps of every vehicle; e.g. "
                          f"trainer.frames_per_batch={num_envs * max(1, fpb // num_envs)}.")
    check_memory(cfg, num_envs)
    shifts = _get(cfg, "trainer.validation_ref_shifts")
    if _get(cfg, "env.soc_ref") is not None and any(float(x) != 0.0 for x in shifts):
        raise ConfigError(f"trainer.validation_ref_shifts={list(shifts)} moves the target off each drive's initial "
                          f"SoC, but env.soc_ref={_get(cfg, 'env.soc_ref')} fixes it; set trainer.validation_ref_shifts=[0.0] "
                          "or env.soc_ref=null.")


def physical_memory_bytes() -> int | None:
    """This machine's physical memory (``os.sysconf``), None where the system does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def memory_estimate(cfg: DictConfig | TrainConfig) -> dict[str, float]:
    """A lower bound of the memory a training allocates, bytes: the replay buffer (float32 observations
    and next observations, actions, rewards and flags per agent and transition, allocated whole at the
    first write), the networks (parameters, targets, gradients and two Adam moments) and one
    collected batch."""
    agents = 2 if _get(cfg, "agent.system") == "multi" else 1
    features = sum(OBSERVATION_FEATURES.get(str(n), 1) for n in _get(cfg, "env.observation"))
    transition = 4 * agents * (2 * features + 8)
    def mlp(inputs: int, cells: int, depth: int, outputs: int) -> int:
        return inputs * cells + max(depth - 1, 0) * cells * cells + cells * outputs + depth * cells + outputs
    actor = mlp(features, _get(cfg, "agent.actor_cells"), _get(cfg, "agent.actor_depth"), 2)
    critic = mlp(agents * (features + 2), _get(cfg, "agent.critic_cells"), _get(cfg, "agent.critic_depth"), 1)
    return {"agent.buffer_size (replay buffer)": float(_get(cfg, "agent.buffer_size")) * transition,
            "agent.actor_cells / agent.critic_cells (networks)": 4.0 * 5 * agents * (actor + critic),
            "trainer.frames_per_batch (a batch)": 2.0 * float(_get(cfg, "trainer.frames_per_batch")) * transition}


def check_memory(cfg: DictConfig | TrainConfig, num_envs: int) -> None:
    """ConfigError when :func:`memory_estimate` exceeds this machine's physical memory, naming the
    sizes and the estimate, before anything is allocated or written."""
    total_mem = physical_memory_bytes()
    if total_mem is None:
        return
    parts = memory_estimate(cfg)
    parts["env.num_envs (the vehicles' state)"] = float(num_envs) * 64 * 1024  # the core's per-vehicle arrays
    need = sum(parts.values())
    if need > total_mem:
        shown = ", ".join(f"{k}: {v / 2**30:.3g} GiB" for k, v in parts.items() if v > 0.01 * need)
        raise ConfigError(f"the config needs at least {need / 2**30:.3g} GiB of memory ({shown}), more than the "
                          f"{total_mem / 2**30:.3g} GiB of this machine; lower those sizes.")


def _check_env(cfg: DictConfig | TrainConfig) -> tuple[Any, int]:
    """The ``env`` group and ``vehicle.name``, checked by the env's own rules (:class:`EnvOptions` and
    :func:`~phev_marl.envs.core.check_env_arguments`); returns the vehicle's battery and ``env.num_envs``."""
    check_cycle_mix("env.cycle", _get(cfg, "env.cycle"))
    backend = _choice(cfg, "env.backend", BACKENDS)
    num_envs = _integer(cfg, "env.num_envs", low=1, hint="e.g. env.num_envs=64")
    if backend == "pettingzoo" and num_envs != 1:
        raise ConfigError(f"env.num_envs={num_envs} needs env.backend=batched (the pettingzoo backend drives one "
                          "vehicle); set env.num_envs=1 or env.backend=batched.")
    rng = _get(cfg, "env.initial_soc_range")
    if rng is not None and (not isinstance(rng, (list, tuple, ListConfig)) or len(rng) != 2):
        raise ConfigError(f"env.initial_soc_range must be null or [low, high], got {rng!r}; e.g. "
                          "env.initial_soc_range=[0.25,0.35].")
    obs = _get(cfg, "env.observation")
    if not isinstance(obs, (list, tuple, ListConfig)) or len(obs) == 0:
        raise ConfigError(f"env.observation must be a non-empty list of features, got {obs!r}; e.g. [t_dem,soc].")
    name = _get(cfg, "vehicle.name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"vehicle.name must be a shipped vehicle name or a TOML path, got {name!r}.")
    if Path(name).suffix == ".toml":
        if not Path(name).is_file():
            raise ConfigError(f"vehicle.name: the file {name!r} does not exist; give an existing TOML file.")
    elif name not in available_vehicles():
        raise ConfigError(f"vehicle.name: unknown vehicle {name!r}; choose one of {available_vehicles()} "
                          "or give the path of a .toml file.")
    try:
        env_args = check_env_arguments(env_options(cfg), name)
    except EnvArgumentError as exc:
        key = "vehicle.name" if exc.argument == "vehicle" else f"env.{exc.argument}"
        raise ConfigError(f"{key}: {str(exc).rstrip('.')} (the override {key}=...).") from None
    return env_args.vehicle.battery, num_envs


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
