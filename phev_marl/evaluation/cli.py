"""``phev-marl compare``: Hydra-style ``key=value`` arguments.

    phev-marl compare methods=rule,ecms,aecms,dp cycles=learning,udds,wltc initial_socs=0.25,0.28,0.30 \\
        out=results/compare runs.multi_agent=RUN_DIR [vehicle=my_car.toml dp.soc_step=1e-4 dp.n_u1=21
        dp.n_u2=21 plots=true allow_unfinished=false]
        [policies.mine=policy.npz policies.other=my_module:my_policy policies.other.system=joint]

``policies.<name>=...`` adds a policy of any library as the method ``<name>``
(:func:`phev_marl.evaluation.harness.load_policy`): an exported file (``.npz``, ``.onnx``, ``.pt``; its
system and env options come from the file) or ``module:callable`` (``policies.<name>.system=multi|joint|single``,
default ``multi``; the default env's options).

Without ``methods``, the baselines run plus every learned method whose run directory is given. Every
argument and run directory is checked before any work starts; errors are printed (no traceback) and the
command exits with status 2.

Example:
    >>> compare_main(["methods=rule,fuzzy"])  # doctest: +SKIP
    2
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from phev_marl._cli_args import as_bool, as_float, as_list, check_keys, default, keys, parse_overrides
from phev_marl.control.cli import DP_CONFIG_KEYS, dp_config_from_args, run_command
from phev_marl.evaluation.compare import BASELINE_METHODS, LEARNED_METHODS, compare
from phev_marl.evaluation.harness import load_policy
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["COMPARE_KEYS", "compare_main"]

COMPARE_KEYS = keys("compare")
"""The keys of ``phev-marl compare`` (their table, defaults and ``--help``: ``phev_marl._cli_args.COMMAND_ARGS``)."""


def compare_main(argv: list[str]) -> int:
    """``phev-marl compare``: write compare.csv, compare.md and plots (see the module docstring)."""
    return run_command(_compare, argv, "compare")


def policy_args(argv: list[str]) -> tuple[list[str], dict[str, dict[str, str]]]:
    """Split ``policies.<name>=SPEC`` and ``policies.<name>.system=S`` off the other arguments:
    ``(the others, {name: {"spec": SPEC, "system": S}})``; ValueError for a key other than these."""
    rest: list[str] = []
    found: dict[str, dict[str, str]] = {}
    for arg in argv:
        key, sep, value = arg.partition("=")
        parts = key.strip().lstrip("+").split(".")
        if parts[0] != "policies" or not sep:
            rest.append(arg)
            continue
        if len(parts) == 2 and parts[1]:
            found.setdefault(parts[1], {})["spec"] = value.strip()
        elif len(parts) == 3 and parts[1] and parts[2] == "system":
            found.setdefault(parts[1], {})["system"] = value.strip()
        else:
            raise ValueError(f"argument {arg!r}: expected policies.<name>=FILE_OR_MODULE:CALLABLE or "
                             "policies.<name>.system=multi|joint|single.")
    for name, entry in found.items():
        if "spec" not in entry:
            raise ValueError(f"policies.{name}.system is given but not policies.{name}=FILE_OR_MODULE:CALLABLE.")
    return rest, found


def _compare(argv: list[str]) -> int:
    argv, policy_specs = policy_args(argv)
    if policy_specs and os.getcwd() not in sys.path:  # module:callable from the current folder, as `python -m` finds it
        sys.path.insert(0, os.getcwd())
    cfg = parse_overrides(argv)
    check_keys(cfg, COMPARE_KEYS, "compare")
    policies = {name: load_policy(e["spec"], e.get("system")) for name, e in policy_specs.items()}
    runs = cfg.get("runs", {})
    if not isinstance(runs, dict):
        raise ValueError("runs must be given per method: runs.multi_agent=DIR runs.single_agent=DIR runs.joint=DIR.")
    if "methods" in cfg:
        methods = as_list(cfg["methods"])
    else:  # the baselines, and each learned method whose run is given
        given = {LEARNED_METHODS.get(k, k) for k, v in runs.items() if str(v)}
        methods = list(BASELINE_METHODS) + [m for m, key in LEARNED_METHODS.items() if key in given]
    cycles = as_list(cfg.get("cycles", default("compare", "cycles")))
    socs = [as_float("initial_socs", x) for x in as_list(cfg.get("initial_socs", default("compare", "initial_socs")))]
    dp_cfg = cfg.get("dp", {})
    if not isinstance(dp_cfg, dict):
        raise ValueError("dp must be given per field: dp.soc_step=1e-4 dp.n_u1=21 dp.n_u2=21.")
    check_keys(dp_cfg, DP_CONFIG_KEYS, "compare (dp.)")
    plots = as_bool("plots", cfg.get("plots", default("compare", "plots")))
    verbose = as_bool("verbose", cfg.get("verbose", default("compare", "verbose")))
    allow_unfinished = as_bool("allow_unfinished", cfg.get("allow_unfinished", default("compare", "allow_unfinished")))
    out = cfg.get("out", default("compare", "out"))
    vehicle = load_vehicle(cfg["vehicle"]) if "vehicle" in cfg else None  # ValueError naming the vehicles
    rows = compare(methods, cycles, socs, out, runs=runs, dp_config=dp_config_from_args(dp_cfg, "dp."),
                   vehicle=vehicle, plots=plots, verbose=verbose, allow_unfinished=allow_unfinished,
                   policies=policies)
    print((Path(out) / "compare.md").read_text())
    print(f"wrote {len(rows)} rows to {Path(out) / 'compare.csv'}")
    return 0
