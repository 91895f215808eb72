"""The training config's value checks, declared on the schema fields and run by one loop.

Each checked field of a schema in :mod:`phev_marl.train.config` carries its rule as metadata,
``actor_lr: float = checked(Number(low=0.0, high=1.0, low_open=True))``; :func:`check_fields` walks the
schema and checks every such field of a composed config with the project's one number validator
(:mod:`phev_marl._validate`). :func:`check_known_keys` rejects keys that no schema field declares (a
``+trainer.bogus=1`` or ``++env.foo=1`` override adds them, and nothing would read them). The rules
across fields are written out in :func:`phev_marl.train.config.validate`.

Example:
    >>> Number(low=0.0, low_open=True)("agent.tau", 0.0, Context())
    Traceback (most recent call last):
    ...
    phev_marl.train.checks.ConfigError: agent.tau must be > 0.0, got 0.0.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING, DictConfig, ListConfig

from phev_marl import cycles as _cycles
from phev_marl._validate import choice, integer, number
from phev_marl.threads import check_threads

__all__ = ["Choice", "ConfigError", "Context", "CycleName", "Integer", "ListOf", "Number", "Soc", "Threads",
           "check_cycle_name", "check_fields", "check_known_keys", "check_override_types", "checked", "field_type",
           "get"]

TEST_CYCLES: tuple[str, ...] = ("udds", "wltc", "wltc_class3b", "wltp")
"""The test cycles of Table 8 (and their aliases): never validation cycles."""


class ConfigError(ValueError):
    """A config value is wrong; the message names the key, what was expected and how to fix it."""


@dataclass
class Context:
    """What some rules need beyond the value: the vehicle's battery (its SoC window), once the env
    part of the config is checked."""

    battery: Any = None


def checked(rule: Any) -> Any:
    """A schema field (no default: the value comes from the YAML) whose value ``rule`` checks."""
    return field(default=MISSING, metadata={"check": rule})


def get(cfg: Any, key: str) -> Any:
    """The value at the dotted ``key`` of a DictConfig, dict or dataclass."""
    node = cfg
    for part in key.split("."):
        node = node[part] if isinstance(node, (DictConfig, dict)) else getattr(node, part)
    return node


def _is_list(value: Any) -> bool:
    return isinstance(value, (list, tuple, ListConfig))


@dataclass(frozen=True)
class Number:
    """A finite real number in bounds (``nullable``: or null)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    hint: str = ""
    nullable: bool = False

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        if value is None and self.nullable:
            return
        number(key, value, low=self.low, high=self.high, low_open=self.low_open, hint=self.hint, error=ConfigError)


@dataclass(frozen=True)
class Integer:
    """An integer in ``[low, high]`` (``nullable``: or null)."""

    low: int
    high: int | None = None
    hint: str = ""
    nullable: bool = False

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        if value is None and self.nullable:
            return
        integer(key, value, low=self.low, high=self.high, hint=self.hint, error=ConfigError)


@dataclass(frozen=True)
class Choice:
    """One of ``choices``."""

    choices: tuple[str, ...]

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        choice(key, value, self.choices, error=ConfigError)


@dataclass(frozen=True)
class Soc:
    """A state of charge inside the vehicle's SoC window (the battery's one rule; ``nullable``: or null)."""

    nullable: bool = False

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        if value is None and self.nullable:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number (a SoC), got {value!r}; e.g. {key}=0.28.")
        try:
            ctx.battery.check_soc(key, value)  # the one SoC rule (phev_marl.sim.params)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


def check_cycle_name(key: str, name: Any) -> None:
    """ConfigError unless ``name`` is a shipped cycle, a learning cycle or the path of a valid CSV."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} must be a cycle name, got {name!r}.")
    try:
        _cycles.load(name)  # cached for shipped names; the learning cycle by name; parses a CSV path
    except (ValueError, OSError) as exc:
        names = list(_cycles.available()) + list(_cycles.LEARNING_NAMES)
        raise ConfigError(f"{key}: unknown cycle {name!r}; choose one of {names} or give the path of a "
                          f"valid CSV file ({exc}).") from None


@dataclass(frozen=True)
class CycleName:
    """A cycle name (:func:`check_cycle_name`); ``not_a_test_cycle``: also none of :data:`TEST_CYCLES`
    (selecting a policy on a test cycle would report a tuned result)."""

    not_a_test_cycle: bool = False

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        check_cycle_name(key, value)
        if self.not_a_test_cycle and str(value).lower() in TEST_CYCLES:
            raise ConfigError(f"{key}={value!r} is a test cycle of Table 8: selecting the "
                              "policy on it would report a tuned result; validate on the training distribution "
                              "(e.g. [learning_fixed]).")


@dataclass(frozen=True)
class ListOf:
    """A list (``nonempty``: of at least one item) of ``what``, each checked by ``item`` as ``key[i]``."""

    item: Any
    what: str
    example: str
    nonempty: bool = True

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        if not _is_list(value) or (self.nonempty and not value):
            raise ConfigError(f"{key} must be a {'non-empty ' if self.nonempty else ''}list of {self.what}, got "
                              f"{value!r}; e.g. {self.example}.")
        for i, x in enumerate(value):
            self.item(f"{key}[{i}]", x, ctx)


@dataclass(frozen=True)
class Threads:
    """``auto`` or a thread count from 1 to the cores this process may use (:func:`phev_marl.threads.check_threads`)."""

    def __call__(self, key: str, value: Any, ctx: Context) -> None:
        if value != "auto":
            check_threads(key, value, error=ConfigError,
                          hint="or auto (2 threads, 1 in a joblib or submitit_local job or on one core)")


def _schema_fields(schema: type) -> list[tuple[dataclasses.Field, Any]]:
    hints = typing.get_type_hints(schema)
    return [(f, hints[f.name]) for f in dataclasses.fields(schema)]


def check_fields(cfg: Any, schema: type, ctx: Context, prefix: str = "", skip: Sequence[str] = ()) -> None:
    """Run the rule of every checked field of ``schema`` (and of its nested schemas) on ``cfg``, in the
    order the fields are declared; the keys in ``skip`` (dotted) are left to their own check."""
    for f, kind in _schema_fields(schema):
        key = prefix + f.name
        if key in skip:
            continue
        if dataclasses.is_dataclass(kind):
            check_fields(cfg, kind, ctx, key + ".", skip)
        elif "check" in f.metadata:
            f.metadata["check"](key, get(cfg, key), ctx)


def field_type(schema: type, key: str) -> Any:
    """The declared type of the dotted ``key`` in ``schema`` (its nested schemas too); None if it has none."""
    kind: Any = schema
    for part in key.split("."):
        if not dataclasses.is_dataclass(kind):
            return None
        names = {f.name: k for f, k in _schema_fields(kind)}
        if part not in names:
            return None
        kind = names[part]
    return kind


def check_override_types(schema: type, overrides: Sequence[str]) -> None:
    """ConfigError for a command-line override whose text does not fit its field's type, before
    Hydra converts it: a bool given anything but true/false (OmegaConf turns ``2`` into true), an
    integer given a float (``agent.buffer_size=1e11``: Hydra's own conversion error otherwise)."""
    for ov in overrides:
        key, sep, value = str(ov).partition("=")
        key, value = key.lstrip("+~"), value.strip()
        if not sep or "," in value or value.startswith(("${", "[", "{")):  # sweeps, interpolations, lists
            continue
        kind = field_type(schema, key)
        if kind is bool and value.lower() not in ("true", "false"):
            raise ConfigError(f"{key} must be true or false, got {value!r}; e.g. {key}=true.")
        if kind is int and not value.lstrip("+-").isdigit() and value.lower() != "null":
            try:
                number_ = float(value)
            except ValueError:
                continue  # not a number: the field's own check names it
            hint = f"; write {int(number_)}" if number_.is_integer() and abs(number_) < 1e30 else ""
            raise ConfigError(f"{key} must be an integer, got {value}{hint}.")


def check_known_keys(cfg: Any, schema: type, prefix: str = "") -> None:
    """ConfigError naming the first key of ``cfg`` that ``schema`` does not declare (Hydra's ``+key=`` and
    ``++key=`` add keys to a config unchecked)."""
    names = {f.name: kind for f, kind in _schema_fields(schema)}
    node = get(cfg, prefix[:-1]) if prefix else cfg
    for name in (node.keys() if isinstance(node, (DictConfig, dict)) else ()):
        key = prefix + str(name)
        if not prefix and name == "hydra":  # Hydra's own node, where a caller composed it in
            continue
        if name not in names:
            raise ConfigError(f"{key} is not a config key: nothing reads it (an override +{key}=... or ++{key}=... "
                              f"adds it unchecked); the keys of {prefix[:-1] or 'the config'} are "
                              f"{', '.join(sorted(names))}. Drop it or fix its spelling.")
        if dataclasses.is_dataclass(names[name]):
            check_known_keys(cfg, names[name], key + ".")
