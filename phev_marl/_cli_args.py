"""``key=value`` arguments of the plain (non-Hydra) sub-commands: one parser for all of them."""

from __future__ import annotations

from collections.abc import Collection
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
