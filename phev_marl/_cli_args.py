"""``key=value`` arguments of the plain (non-Hydra) sub-commands: their definitions, one parser, one set
of value readers (:func:`as_float`, :func:`as_bool` ...) and the ``--help`` text generated from those
same definitions.

Each sub-command's keys are an :class:`Arg` table in :data:`COMMAND_ARGS`; the command's parser
accepts exactly those keys (:func:`keys`) and takes its defaults from them (:func:`default`), and
``phev-marl <command> --help`` prints them (:func:`help_text`). ``phev-marl train`` is Hydra's
(``phev-marl train --help`` lists its config groups and keys).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["Arg", "COMMAND_ARGS", "as_bool", "as_float", "as_int", "as_list", "check_keys", "default", "help_text", "keys",
           "parse_overrides", "wants_help"]


@dataclass(frozen=True)
class Arg:
    """One ``key=value`` argument: its name, type, default (None: unset), meaning and whether it is required."""

    name: str
    type: str
    default: str | None
    help: str
    required: bool = False


def _table(*args: Arg) -> dict[str, Arg]:
    return {a.name: a for a in args}


COMMAND_ARGS: dict[str, dict[str, Arg]] = {
    "simulate": _table(
        Arg("cycle", "str", "wltc", "a shipped cycle name, learning[_fixed], or a CSV path (docs/cycles.md)"),
        Arg("initial_soc", "float", "0.28", "SoC at the start, inside the vehicle's SoC window"),
        Arg("controller", "str", "thermostat", "thermostat | ev (MG2 only)"),
        Arg("vehicle", "str", "immd_phev", "a shipped vehicle name or a TOML path"),
        Arg("initial_engine_temp_c", "float", None, "engine temperature at the start, deg C (a cold start: the "
            "engine warms and cools, docs/model.md 'Engine temperature'); default: the warm engine"),
        Arg("ambient_temp_c", "float", None, "ambient with initial_engine_temp_c, deg C (default 25)"),
    ),
    "evaluate": _table(
        Arg("run_dir", "path", None, "a `phev-marl train` run directory", required=True),
        Arg("cycle", "list[str]", "wltc", "comma-separated cycles, e.g. udds,wltc"),
        Arg("initial_soc", "float", None, "SoC at the start; default: the run's trainer.eval_initial_soc or env.initial_soc"),
        Arg("agent", "str", None, "mg1 | mg2: only that agent's actor of a multi-agent run (the other at its fixed command)"),
        Arg("policy", "str", "best", "best (the best-validated policy) | last"),
        Arg("out", "path", None, "also write the results as JSON to this file"),
        Arg("allow_unfinished", "bool", "false", "accept a run whose metrics.json status is not done"),
        Arg("vehicle", "str", None, "drive another vehicle: a shipped name or a TOML path (default: the run's)"),
    ),
    "compare": _table(
        Arg("methods", "list[str]", None, "methods to compare, some of rule,ecms,aecms,dp,single,joint,multi (learned ones "
            "need runs.<key>); default: rule,ecms,aecms,dp and each learned method whose run is given"),
        Arg("cycles", "list[str]", "learning,udds,wltc", "cycles of the comparison (paper Table 8)"),
        Arg("initial_socs", "list[float]", "0.25,0.28,0.30", "initial SoCs"),
        Arg("out", "path", "compare_out", "output folder: compare.csv, compare.md, plots"),
        Arg("runs", "group", None, "runs.multi_agent=DIR runs.single_agent=DIR runs.joint=DIR ... (trained run dirs)"),
        Arg("policies", "group", None, "policies.<name>=FILE.npz|.onnx|.pt or policies.<name>=module:callable "
            "[policies.<name>.system=multi|joint|single]: any policy as the method <name>"),
        Arg("dp", "group", None, "DP settings: dp.soc_step, dp.n_u1, dp.n_u2, dp.terminal, dp.soc_tol, dp.credit_surplus, dp.prune"),
        Arg("plots", "bool", "true", "write the SoC and fuel plots"),
        Arg("verbose", "bool", "true", "print progress"),
        Arg("allow_unfinished", "bool", "false", "accept runs whose metrics.json status is not done"),
        Arg("vehicle", "str", None, "a shipped vehicle name or a TOML path (default: the reference car, immd_phev)"),
    ),
    "dp": _table(
        Arg("cycle", "str", None, "the cycle", required=True),
        Arg("initial_soc", "float", None, "SoC at the start", required=True),
        Arg("soc_step", "float", "1e-4", "SoC grid step"),
        Arg("n_u1", "int", "41", "MG1 action grid points"),
        Arg("n_u2", "int", "21", "MG2 action grid points"),
        Arg("terminal", "str", "ge", "terminal SoC rule: ge (end SoC >= initial) | eq"),
        Arg("soc_tol", "float", "0", "tolerance of the terminal SoC rule"),
        Arg("credit_surplus", "bool", "false", "credit an end SoC above the initial one at the charging price"),
        Arg("prune", "bool", None, "prune unreachable SoC states (default: the solver's choice)"),
        Arg("convergence", "bool", "false", "also check grid convergence (a finer grid)"),
        Arg("out", "path", "dp_<cycle>_<initial_soc>", "output folder: trajectory.npz/.csv, dp.json"),
        Arg("vehicle", "str", None, "a shipped vehicle name or a TOML path (default: the reference car, immd_phev)"),
    ),
    "report": _table(
        Arg("sweep_dir", "list[path]", None, "one or more Hydra multirun dirs, comma-separated", required=True),
        Arg("out", "path", None, "output folder (default: <sweep_dir>/report)"),
        Arg("fe_cycle", "str", None, "the cycle of the fuel-economy column (default: each sweep's evaluation cycle)"),
        Arg("ce_window", "int", None, "convergence moving-average window, episodes (default: the runs' own)"),
        Arg("ce_band", "float", None, "convergence band, relative (default: the runs' own)"),
        Arg("level", "float", "0.95", "confidence level of the intervals, in (0, 1)"),
        Arg("std_from", "float", None, "first episode of the reward std (Table 7)"),
        Arg("figures", "bool", "true", "write the figures"),
    ),
    "studies": _table(
        Arg("studies", "list[str]", "critic_depth,learning_rate,ou_noise,relevance_ratio,systems",
            "the studies to run (docs/reproduction.md)"),
        Arg("seeds", "list[int]", "0,1,2,3,4", "the seed axis of every study"),
        Arg("n_jobs", "int", "2", "jobs at a time (Hydra's joblib launcher; 1: one after the other)"),
        Arg("out", "path", "multirun", "one sweep dir per study: <out>/<study>; wall_times.json"),
        Arg("report_dir", "path", None, "the report's folder (default: <out>/report)"),
        Arg("report", "bool", "true", "run `phev-marl report` on the finished studies"),
        Arg("rerun", "bool", "false", "train a study again although its sweep dir holds a finished multirun"),
        Arg("dry_run", "bool", "false", "print the commands, run nothing"),
        Arg("train", "group", None, "train.<key>=value: a `phev-marl train` override given to every job"),
    ),
    "export": _table(
        Arg("run_dir", "path", None, "a `phev-marl train` run directory", required=True),
        Arg("format", "str", "numpy", "numpy (.npz, runs with numpy alone) | onnx (.onnx, extra 'export') | torchscript (.pt)"),
        Arg("out", "path", None, "the file, with the format's suffix (default: <run_dir>/export/policy_<policy>.<suffix>)"),
        Arg("policy", "str", "best", "best (the best-validated policy) | last"),
        Arg("allow_unfinished", "bool", "false", "accept a run whose metrics.json status is not done"),
    ),
}
"""Every plain sub-command's arguments (the ``--help`` text and the parsers' key sets come from here)."""


def keys(command: str) -> set[str]:
    """The keys ``command`` accepts."""
    return set(COMMAND_ARGS[command])


def default(command: str, key: str) -> str | None:
    """The default of ``key`` of ``command`` (a string, as on the command line; None if it has none)."""
    return COMMAND_ARGS[command][key].default


def wants_help(argv: list[str]) -> bool:
    """Whether the arguments ask for help (``-h``, ``--help`` or ``help``)."""
    return any(a in ("-h", "--help") for a in argv) or argv[:1] == ["help"]


def help_text(command: str, summary: str = "") -> str:
    """The ``--help`` text of ``command``: usage, then each key with its type, default and meaning."""
    args = COMMAND_ARGS[command]
    required = [a.name for a in args.values() if a.required]
    usage = " ".join(["usage: phev-marl", command, *(f"{k}=..." for k in required), "[key=value ...]"])
    lines = [usage]
    if summary:
        lines += ["", summary]
    lines += ["", "keys:"]
    width = max(len(a.name) for a in args.values())
    twidth = max(len(a.type) for a in args.values())
    for a in args.values():
        dflt = " (required)" if a.required else "" if a.default is None else f" (default: {a.default})"
        lines.append(f"  {a.name:<{width}}  {a.type:<{twidth}}  {a.help}{dflt}")
    return "\n".join(lines)


def parse_overrides(argv: list[str], allowed: Collection[str] | Mapping[str, Any] | None = None,
                    example: str = "") -> dict[str, Any]:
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
            keys_ = f"; keys: {', '.join(sorted(allowed))}" if allowed else ""
            raise ValueError(f"argument {arg!r} is not key=value{keys_}{hint}; --help lists the keys.")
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
