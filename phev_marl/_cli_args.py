"""``key=value`` arguments of the plain (non-Hydra) sub-commands: one parser and one set of value readers
for all of them (``compare``, ``dp``, ``simulate``, ``evaluate``, ``report``)."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any


def parse_overrides(argv: list[str], allowed: Collection[str] | None = None, example: str = "") -> dict[str, Any]:
    """``["a=1", "b.c=x"]`` -> ``{"a": "1", "b": {"c": "x"}}`` (values stay strings; a leading ``+``
    is dropped).

    Args:
        argv: the arguments.
        allowed: the accepted top-level keys (None: any); an unknown key raises and lists them.
        example: an example command line for the error messages.

    Example:
        >>> parse_overrides(["cycle=udds", "runs.multi=out/a"], allowed={"cycle", "runs"})
        {'cycle': 'udds', 'runs': {'multi': 'out/a'}}
    """
    hint = f" (e.g. {example})" if example else ""
    out: dict[str, Any] = {}
    for arg in argv:
        if "=" not in arg:
            keys = f"; keys: {', '.join(sorted(allowed))}" if allowed else ""
            raise ValueError(f"argument {arg!r} is not key=value{keys}{hint}.")
        key, value = arg.split("=", 1)
        key = key.strip().lstrip("+")
        if not key:
            raise ValueError(f"argument {arg!r} has an empty key.")
        parts = key.split(".")
        if allowed is not None and parts[0] not in allowed:
            raise ValueError(f"unknown key {parts[0]!r}; keys: {', '.join(sorted(allowed))}{hint}.")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"argument {arg!r}: {p!r} is both a value and a group.")
        node[parts[-1]] = value.strip()
    return out


def as_list(value: Any) -> list[str]:
    """``"a,b"`` or ``"[a, 'b']"`` -> ``["a", "b"]``."""
    s = str(value).strip().strip("[]")
    return [x.strip().strip("'\"") for x in s.split(",") if x.strip()]


def as_float(name: str, value: Any) -> float:
    """``value`` as a float; ValueError naming ``name`` otherwise."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}.") from None


def as_int(name: str, value: Any) -> int:
    """``value`` as an int; ValueError naming ``name`` otherwise."""
    try:
        return int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer, got {value!r}.") from None


def as_bool(name: str, value: Any) -> bool:
    """``true/false`` (also ``1/0``, ``yes/no``, ``on/off``) as a bool; ValueError naming ``name`` otherwise."""
    s = str(value).strip().lower()
    if s in ("1", "true", "yes", "on"):
        return True
    if s in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{name} must be true or false, got {value!r}.")


def check_keys(cfg: Mapping[str, Any], allowed: Collection[str], command: str) -> None:
    """ValueError listing the keys of ``cfg`` outside ``allowed`` (and the accepted ones)."""
    unknown = sorted(set(cfg) - set(allowed))
    if unknown:
        raise ValueError(f"phev-marl {command}: unknown argument(s) {', '.join(unknown)}; expected "
                         f"{', '.join(sorted(allowed))}.")
