"""The env's options: one frozen dataclass, :class:`EnvOptions`, and its named presets.

Every view of the env (PettingZoo ``multimode_phev_v0``, the Gymnasium ids and their vector envs, the
TorchRL env) takes ``options=`` (an :class:`EnvOptions`) or ``preset=`` (a name of :data:`PRESETS`),
plus keyword overrides of single fields; with none of them it builds the **default** env, the one
``phev-marl train`` trains and the README's results come from. ``preset="paper"`` is the paper's
literal env (Hua et al. 2023, eq. 18-26).

Each field's default is written once, here; the training config's ``env`` group is generated from
these fields (:func:`phev_marl.train.config.register_configs`), checkpoints and exported policies
store :meth:`EnvOptions.to_dict` and read it back with :meth:`EnvOptions.from_dict`. Every field is
checked once, when the options are made (:meth:`EnvOptions.__post_init__`); what depends on the
vehicle (the SoCs against its window, the observation's scaling) is checked where the vehicle is
known (:func:`phev_marl.envs.core.check_env_arguments`).

Example:
    >>> EnvOptions().relevance_ratio, EnvOptions.preset("paper").observation
    (0.2, ('t_dem', 'soc'))
    >>> make_options(preset="paper", relevance_ratio=0.4).relevance_ratio
    0.4
    >>> EnvOptions(alpha=0.0)
    Traceback (most recent call last):
    ...
    phev_marl.envs.options.EnvArgumentError: alpha must be > 0.0, got 0.0.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping, Sequence
from typing import Any, Callable, Optional

import numpy as np

from phev_marl._validate import integer
from phev_marl._validate import number as finite_number  # the project's one number validator
from phev_marl.envs.observation import resolve_observation
from phev_marl.envs.rules import check_charge_ceiling, check_mg1_start_threshold

__all__ = ["MULTI_ONLY_OPTIONS", "OPTION_NAMES", "PRESETS", "EnvArgumentError", "EnvOptions", "make_options", "option_docs"]


class EnvArgumentError(ValueError):
    """An env option is wrong; ``argument`` names it (the config layer maps it to ``env.<argument>``)."""

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(message)
        self.argument = argument


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}.")
    return bool(value)


def _soc_pair(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or len(value) != 2:
        raise ValueError(f"{name} must be null or a (low, high) pair, got {value!r}; e.g. {name}=[0.25, 0.35].")
    lo = finite_number(f"{name}[0]", value[0])
    hi = finite_number(f"{name}[1]", value[1])
    if not lo <= hi:
        raise ValueError(f"{name} {tuple(value)!r} must have low <= high.")
    return lo, hi


def _cycle(name: str, value: Any) -> Any:
    """A cycle name, a :class:`~phev_marl.cycles.DriveCycle`, or a non-empty sequence of them (a mix).
    Names are resolved by the core (:func:`phev_marl.envs.core.cycle_mix`), which names a bad entry."""
    if isinstance(value, str) or hasattr(value, "step_speed_mps"):
        return value
    if isinstance(value, Sequence) and not isinstance(value, bytes):
        if not value:
            raise ValueError(f"{name} is an empty list; give a cycle name such as 'learning', or a list of them "
                             "such as ['learning', 'us06'].")
        return tuple(value)
    raise ValueError(f"{name} must be a cycle name, a DriveCycle or a list of them, got {value!r} "
                     f"({type(value).__name__}); e.g. {name}='udds'.")


def _number(low: float | None = None, high: float | None = None, low_open: bool = False,
            hint: str = "") -> Callable[[str, Any], float]:
    return lambda name, v: finite_number(name, v, low=low, high=high, low_open=low_open, hint=hint)


def _optional_number(name: str, value: Any) -> float | None:
    return None if value is None else finite_number(name, value)


def _option(default: Any, doc: str, check: Callable[[str, Any], Any], hydra_type: Any, unit: str = "1",
            multi_only: bool = False) -> Any:
    """A field of :class:`EnvOptions`: its default, a one-line meaning, its unit, the check that makes
    its value (called as ``check(name, value)``; ValueError naming it), the type of its key in the
    training config, and whether only the two-agent env reads it."""
    return dataclasses.field(default=default, metadata={"doc": doc, "unit": unit, "check": check,
                                                         "hydra_type": hydra_type, "multi_only": multi_only})


@dataclasses.dataclass(frozen=True)
class EnvOptions:
    """Every option of the env (all views), with the product's defaults (what ``phev-marl train`` trains).

    The fields, their units and meanings are also the table of docs/env.md ("Options") and the keys
    of the training config's ``env`` group (``env.<field>=...``). :data:`PRESETS` names other setups;
    :meth:`replace` changes single fields (checked again).
    """

    cycle: Any = _option("learning", "the training cycle: learning (four phases reshuffled at every reset), "
                         "learning_fixed, a shipped name, a CSV path, or a list of them (each episode draws one)",
                         _cycle, Any, unit="-")
    initial_soc: float | tuple[float, float] = _option(
        0.28, "SoC at the start of each episode (the paper's 0.28); in the API also a (low, high) range drawn "
        "uniformly", lambda name, v: finite_number(name, v) if not isinstance(v, (Sequence, np.ndarray)) or
        isinstance(v, str) else _soc_pair(name, v), float)
    initial_soc_range: Optional[tuple[float, float]] = _option(
        None, "[low, high]: each episode's initial SoC drawn uniformly (overrides initial_soc); null = fixed",
        _soc_pair, Optional[list[float]])
    relevance_ratio: float = _option(0.2, "R_rel of eq. 24 in [0, 1] (the paper's best)", _number(0.0, 1.0), float,
                                     multi_only=True)
    alpha: float = _option(0.1, "reward scale of power losses", _number(0.0, low_open=True), float, unit="1/kW")
    beta_low: float = _option(300.0, "SoC-deficit weight of eq. 23 below soc_ref (calibration: docs/env.md)",
                              _number(0.0), float)
    beta_high: float = _option(100.0, "SoC-surplus weight above soc_ref (0 = the paper's eq. 23)", _number(0.0),
                               float)
    equivalence_factor: float = _option(
        2.652, "price of cell energy in r_global, J of fuel per J: ECMS's factor tuned on learning_fixed "
        "(1 = the paper's eq. 25; docs/env.md, Rewards)", _number(0.0, 20.0), float, unit="J/J")
    soc_ref: Optional[float] = _option(None, "SoC target of eq. 22-23; null = each episode's initial SoC",
                                       _optional_number, Optional[float])
    observation: tuple[str, ...] = _option(
        ("t_dem", "soc", "speed", "accel", "engine_on"), "observed features (the paper's eq. 18: [t_dem, soc]); "
        "also prev_actions, progress, agent_id, own_prev_action", lambda name, v: resolve_observation(v),
        list[str], unit="-")
    reward_includes_motor_losses: bool = _option(
        True, "add the MG1/MG2 and friction-brake losses to P_loss (false = the paper's Loss_eng + Loss_batt)",
        _flag, bool, unit="-")
    soc_shaping: float = _option(0.99, "discount of the potential-based SoC shaping; 0 = off (the paper)",
                                 _number(0.0, 0.999999), float)
    mg1_start_threshold: float = _option(
        0.1, "MG1 load fraction that starts a stopped engine (hysteresis; 0.02 = none, the paper's)",
        lambda name, v: check_mg1_start_threshold(v), float)
    mg1_min_load: float = _option(
        0.35, "MG1's generating command is min_load + (1 - min_load) * g (0 = g itself, the paper's; 0.35: 37 kW)",
        _number(0.0, 0.9), float)
    mg1_min_on_s: int = _option(
        30, "least run time of a started engine: MG1 keeps generating until then (0 = none, the paper's; "
        "rule-based and ECMS: 30)", lambda name, v: integer(name, v, low=0, high=600,
                                                           hint="1 s steps, 0 = no minimum run time"),
        int, unit="s")
    braking_soc: bool = _option(
        False, "the SoC term and soc feature add the SoC an electric stop from the current speed returns "
        "(false = the SoC itself, the paper's)", _flag, bool, unit="-")
    soc_ref_offset: float = _option(
        0.0, "each episode's target is its initial SoC + U(-d, d) (0 = the initial SoC itself)", _number(0.0, 0.1),
        float)
    charge_ceiling: Optional[float] = _option(
        0.012, "no engine charging (MG1 idle, MG2 >= 0) while SoC + a stop's return >= target + this, released "
        "0.003 below; null = off (the paper's). Applied by the learned controllers and the trainer's validation, "
        "and by the env itself only with charge_ceiling_in_training", lambda name, v: check_charge_ceiling(v),
        Optional[float])
    charge_ceiling_in_training: bool = _option(
        False, "the env applies charge_ceiling itself; false: only the learned controllers and the trainer's "
        "validation do (a supervisor over a policy trained without it)", _flag, bool, unit="-")
    mg1_start_cost: bool = _option(False, "mg1's local reward also pays the whole engine-start fuel", _flag, bool,
                                   unit="-", multi_only=True)
    mg2_soc_term: bool = _option(False, "mg2's local reward also has the SoC term (false = the paper's: the engine "
                                 "loss alone)", _flag, bool, unit="-", multi_only=True)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            try:
                value = f.metadata["check"](f.name, getattr(self, f.name))
            except EnvArgumentError:
                raise
            except ValueError as exc:
                raise EnvArgumentError(f.name, str(exc)) from None
            object.__setattr__(self, f.name, value)
        if self.soc_ref_offset > 0.0 and self.soc_ref is not None:
            raise EnvArgumentError("soc_ref_offset", f"soc_ref_offset={self.soc_ref_offset} moves each episode's "
                                   f"target away from its initial SoC, but soc_ref={self.soc_ref} fixes the "
                                   "target; set one of them.")

    # -- making options ------------------------------------------------------------------------

    @classmethod
    def preset(cls, name: str = "default", **overrides: Any) -> EnvOptions:
        """The options of preset ``name`` (:data:`PRESETS`), with ``overrides`` of single fields."""
        if name not in PRESETS:
            raise EnvArgumentError("preset", f"unknown preset {name!r}; choose one of {list(PRESETS)}.")
        return cls(**_checked_keys({**PRESETS[name], **overrides}))

    def replace(self, **overrides: Any) -> EnvOptions:
        """A copy with ``overrides`` of single fields (checked; an unknown name is an error naming it)."""
        return dataclasses.replace(self, **_checked_keys(overrides)) if overrides else self

    def to_dict(self) -> dict[str, Any]:
        """The options as plain Python values (lists for tuples; a DriveCycle by its name): what
        checkpoints, exported files and the training config hold."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "cycle":
                v = [_cycle_name(c) for c in v] if isinstance(v, tuple) else _cycle_name(v)
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "options") -> EnvOptions:
        """Options from :meth:`to_dict`'s form (a checkpoint's, an exported file's or a run's ``env`` config).

        The one rule for older files: a field the file lacks did not exist when it was written, so it
        takes the value that reproduces the behaviour of then, the ``paper`` preset's (every option was
        added switched off); keys that are not options (``backend``, ``num_envs``) are ignored.
        """
        if not isinstance(data, Mapping):
            raise EnvArgumentError("options", f"{source}: the env options must be a mapping of option names to "
                                   f"values, got {type(data).__name__}.")
        names = {f.name for f in dataclasses.fields(cls)}
        values = {**PRESETS["paper"], **{k: v for k, v in data.items() if k in names}}
        for key in ("observation", "initial_soc_range", "cycle"):  # config lists (ListConfig) as plain lists
            v = values.get(key)
            if v is not None and not isinstance(v, str) and isinstance(v, Sequence):
                values[key] = [str(x) if key == "cycle" else x for x in v]
        return cls(**values)

    @property
    def env_charge_ceiling(self) -> float | None:
        """The ceiling the env itself applies: ``charge_ceiling`` with ``charge_ceiling_in_training``, else None."""
        return self.charge_ceiling if self.charge_ceiling_in_training else None

    def as_driven(self) -> EnvOptions:
        """These options as the learned controllers drive them: the env applies ``charge_ceiling`` itself
        (what the trainer's validation and ``compare`` score, and what an evaluation of another library's
        policy should use to be compared with ours)."""
        return self if self.charge_ceiling is None or self.charge_ceiling_in_training else self.replace(
            charge_ceiling_in_training=True)

    def initial_soc_spec(self) -> float | tuple[float, float]:
        """The initial SoC: ``initial_soc_range`` if set, else ``initial_soc``."""
        return self.initial_soc if self.initial_soc_range is None else self.initial_soc_range


def _cycle_name(c: Any) -> str:
    return c if isinstance(c, str) else str(getattr(c, "name", c))


MULTI_ONLY_OPTIONS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EnvOptions) if f.metadata["multi_only"])
"""Options of the two-agent hand-shaking rewards only: the single-agent and joint views refuse them as overrides."""

OPTION_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EnvOptions))
"""Every option's name, in field order."""

PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {
        "observation": ("t_dem", "soc"),  # the paper's state (eq. 18)
        "soc_shaping": 0.0,  # the literal reward (no potential-based shaping)
        "beta_high": 0.0,  # eq. 23: no SoC term above the target
        "equivalence_factor": 1.0,  # eq. 25: r_global = -alpha * P_loss
        "reward_includes_motor_losses": False,  # P_loss = Loss_eng + Loss_batt
        "mg1_start_threshold": 0.02,  # MG1's action as the plain load fraction: no hysteresis,
        "mg1_min_load": 0.0,  # no minimum load
        "mg1_min_on_s": 0,  # and no minimum engine run time
        "charge_ceiling": None,  # no charge ceiling
        "charge_ceiling_in_training": True,  # (nothing to supervise)
    },
}
"""Named setups of :class:`EnvOptions`, as overrides of the defaults:

* ``default``: the product's env (the defaults themselves; what ``phev-marl train`` trains);
* ``paper``: the paper's literal env (Hua et al. 2023: state eq. 18, rewards eq. 22-26, the plain MG1
  load fraction, no ceiling).
"""


def _checked_keys(overrides: Mapping[str, Any]) -> dict[str, Any]:
    unknown = [k for k in overrides if k not in OPTION_NAMES]
    if unknown:
        key = unknown[0]
        close = difflib.get_close_matches(key, OPTION_NAMES, n=1)
        raise EnvArgumentError(key, f"{key!r} is not an env option" + (f"; did you mean {close[0]!r}?" if close else "")
                               + f" The options: {list(OPTION_NAMES)} (phev_marl.envs.EnvOptions).")
    return dict(overrides)


def make_options(options: EnvOptions | None = None, preset: str | None = None, **overrides: Any) -> EnvOptions:
    """The options of a view: ``options`` or preset ``preset`` (``"default"`` if neither), with ``overrides``.

    Every view calls this one function, so ``parallel_env()``, ``gym.make(id)`` and ``make_torchrl_env(system)``
    build the same default env, and ``parallel_env(preset="paper", relevance_ratio=0.4)`` works everywhere.
    """
    if options is not None and preset is not None:
        raise EnvArgumentError("preset", f"give options= or preset=, not both (got preset={preset!r}); add single "
                               "changes as keyword overrides.")
    if options is not None and not isinstance(options, EnvOptions):
        raise EnvArgumentError("options", f"options must be a phev_marl.envs.EnvOptions, got "
                               f"{type(options).__name__}; e.g. options=EnvOptions.preset('paper').")
    base = options if options is not None else EnvOptions.preset(preset or "default")
    return base.replace(**overrides)


def option_docs() -> list[tuple[str, Any, str, str]]:
    """``(name, default, unit, meaning)`` of every option, in field order (docs/env.md's table, ``--help``)."""
    return [(f.name, f.default, f.metadata["unit"], f.metadata["doc"]) for f in dataclasses.fields(EnvOptions)]
