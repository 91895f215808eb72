"""``phev-marl compare``: Hydra-style ``key=value`` arguments.

    phev-marl compare methods=rule,ecms,aecms,dp cycles=learning,udds,wltc initial_socs=0.25,0.28,0.30 \\
        out=results/compare runs.multi_agent=RUN_DIR [vehicle=my_car.toml dp.soc_step=1e-4 dp.n_u1=21
        dp.n_u2=21 plots=true allow_unfinished=false]

Without ``methods``, the baselines run plus every learned method whose run directory is given. Every
argument and run directory is checked before any work starts; errors are printed (no traceback) and the
command exits with status 2.

Example:
    >>> compare_main(["methods=rule,fuzzy"])  # doctest: +SKIP
    2
"""

from __future__ import annotations

from pathlib import Path

from phev_marl._cli_args import as_bool, as_float, as_list, check_keys, default, keys, parse_overrides
from phev_marl.control.cli import DP_CONFIG_KEYS, dp_config_from_args, run_command
from phev_marl.evaluation.compare import BASELINE_METHODS, LEARNED_METHODS, compare
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["COMPARE_KEYS", "compare_main"]

COMPARE_KEYS = keys("compare")
"""The keys of ``phev-marl compare`` (their table, defaults and ``--help``: ``phev_marl._cli_args.COMMAND_ARGS``)."""


def compare_main(argv: list[str]) -> int:
    """``phev-marl compare``: write compare.csv, compare.md and plots (see the module docstring)."""
    return run_command(_compare, argv, "compare")


def _compare(argv: list[str]) -> int:
    cfg = parse_overrides(argv)
    check_keys(cfg, COMPARE_KEYS, "compare")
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
                   vehicle=vehicle, plots=plots, verbose=verbose, allow_unfinished=allow_unfinished)
    print((Path(out) / "compare.md").read_text())
    print(f"wrote {len(rows)} rows to {Path(out) / 'compare.csv'}")
    return 0
