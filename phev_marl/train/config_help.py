"""What ``phev-marl train --help`` says about each key: its value in the composed config and its
meaning, read from the comment beside the key's field in the schemas of
:mod:`phev_marl.train.config` (the one place keys are described; nothing is copied here).

Hydra's help template (``hydra.help.template`` in ``conf/config.yaml``) calls the OmegaConf resolver
:data:`RESOLVER` registered by :func:`register_help_resolver`; the text therefore follows the
overrides on the command line (``phev-marl train agent=maddpg --help``).

Example:
    >>> descriptions()["agent.gamma"]
    'discount factor per 1 s step'
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import tokenize
from functools import lru_cache
from typing import Any

from omegaconf import DictConfig, OmegaConf

from phev_marl.train import config as _config

__all__ = ["RESOLVER", "descriptions", "key_help", "register_help_resolver"]

RESOLVER = "phev_marl.key_help"
"""The resolver's name, as ``conf/config.yaml`` calls it: ``${phev_marl.key_help:}``."""


def _field_comments(cls: type) -> dict[str, str]:
    """Each field of the dataclass ``cls`` and the comment at the end of its line (if any)."""
    source = inspect.getsource(cls)
    comments = {tok.start[0]: tok.string.lstrip("#").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    body = ast.parse(source).body[0]
    assert isinstance(body, ast.ClassDef)
    lines = source.splitlines()
    out: dict[str, str] = {}
    for node in body.body:  # the comment stands beside the field (any of its lines) or on the line above it
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            found = [comments[n] for n in range(node.lineno, (node.end_lineno or node.lineno) + 1) if n in comments]
            above = node.lineno - 1
            if not found and above in comments and lines[above - 1].lstrip().startswith("#"):
                found = [comments[above]]
            if found:
                out[node.target.id] = found[-1]
    return out


@lru_cache(maxsize=1)
def descriptions() -> dict[str, str]:
    """Dotted key (``agent.noise.sigma``) -> the meaning of its schema field: its ``doc`` metadata (the env
    group, generated from :class:`~phev_marl.envs.options.EnvOptions`), else the comment beside it (a field
    without one: the first line of its dataclass's docstring)."""
    out: dict[str, str] = {}

    def walk(cls: type, prefix: str) -> None:
        fields = dataclasses.fields(cls)
        # a generated schema (the env group, from EnvOptions) carries its meanings as field metadata
        comments = {} if all("doc" in f.metadata for f in fields) else _field_comments(cls)
        summary = (inspect.getdoc(cls) or "").split("\n")[0]
        for f in fields:
            factory = f.default_factory
            if factory is not dataclasses.MISSING and dataclasses.is_dataclass(factory):
                walk(factory, f"{prefix}{f.name}.")
            elif "doc" in f.metadata or f.name in comments or summary:
                out[prefix + f.name] = f.metadata.get("doc") or comments.get(f.name, summary)

    walk(_config.TrainConfig, "")
    return out


def _value(v: Any) -> str:
    """A value as an override would write it."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_value(x) for x in v) + "]"
    return str(v)


def key_help(cfg: DictConfig) -> str:
    """Every key of ``cfg`` (the ``hydra`` node left out): ``key=value``, then its description."""
    container = OmegaConf.to_container(cfg, resolve=False)
    assert isinstance(container, dict)
    known = descriptions()
    lines: list[str] = []

    def walk(node: dict, prefix: str) -> None:
        for key, value in node.items():
            if prefix == "" and key == "hydra":
                continue
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
                continue
            name = prefix + str(key)
            lines.append(f"{name}={_value(value)}")
            lines.append(f"    {known.get(name, '(no description in the schema)')}")

    walk(container, "")
    return "\n".join(lines)


def register_help_resolver() -> None:
    """Register :data:`RESOLVER` with OmegaConf (idempotent). Its text has every ``$`` doubled: Hydra
    passes the resolved template through ``string.Template``."""
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, lambda *, _root_: key_help(_root_).replace("$", "$$"),
                                        use_cache=False)
