"""``phev-marl dp``: Hydra-style ``key=value`` arguments.

    phev-marl dp cycle=wltc initial_soc=0.28 [soc_step=1e-4 n_u1=21 n_u2=21 terminal=ge soc_tol=0
        credit_surplus=false convergence=false out=DIR]

``phev-marl compare`` (which also runs learned policies) lives one layer up, in
:mod:`phev_marl.evaluation.cli`. Errors in the arguments are printed (no traceback) and the command
exits with status 2.

Example:
    >>> dp_config_from_args({"soc_step": "1e-3", "n_u1": "5"}).n_u1
    5
"""

from __future__ import annotations

import csv
import json
import sys
from typing import Any

import numpy as np

from phev_marl import cycles as _cycles
from phev_marl._cli_args import as_bool, as_float, as_int, check_keys, keys, parse_overrides
from phev_marl._io import check_output
from phev_marl.control.dp import DPConfig, convergence_check, solve_dp
from phev_marl.sim.vehicle import load_vehicle

__all__ = ["DP_CONFIG_KEYS", "DP_KEYS", "dp_config_from_args", "dp_main", "run_command"]

DP_KEYS = keys("dp")
"""The keys of ``phev-marl dp`` (their table: ``phev_marl._cli_args.COMMAND_ARGS["dp"]``)."""
DP_CONFIG_KEYS = tuple(sorted(DP_KEYS - {"cycle", "initial_soc", "out", "convergence"}))
"""The :class:`~phev_marl.control.dp.DPConfig` fields a command line can set (``dp``; ``compare`` as ``dp.*``)."""


def dp_config_from_args(cfg: dict[str, Any], prefix: str = "") -> DPConfig:
    """A :class:`~phev_marl.control.dp.DPConfig` from ``key=value`` strings; errors name ``prefix + key``."""
    kw: dict[str, Any] = {}
    if "soc_step" in cfg:
        kw["soc_step"] = as_float(prefix + "soc_step", cfg["soc_step"])
    for k in ("n_u1", "n_u2"):
        if k in cfg:
            kw[k] = as_int(prefix + k, cfg[k])
    if "terminal" in cfg:
        kw["terminal"] = str(cfg["terminal"])
    if "soc_tol" in cfg:
        kw["soc_tol"] = as_float(prefix + "soc_tol", cfg["soc_tol"])
    if "credit_surplus" in cfg:
        kw["credit_surplus"] = as_bool(prefix + "credit_surplus", cfg["credit_surplus"])
    if "prune" in cfg:
        kw["prune"] = as_bool(prefix + "prune", cfg["prune"])
    return DPConfig(**kw)


def run_command(fn, argv: list[str], command: str) -> int:  # noqa: ANN001 - fn(argv) -> exit code
    """``fn(argv)``, with a ValueError printed as ``phev-marl <command>: error: ...`` and exit code 2."""
    try:
        return fn(argv)
    except ValueError as exc:
        print(f"phev-marl {command}: error: {exc}", file=sys.stderr)
        return 2


def dp_main(argv: list[str]) -> int:
    """``phev-marl dp``: print the DP optimum and save its trajectory (npz + csv + json) to ``out``."""
    return run_command(_dp, argv, "dp")


def _dp(argv: list[str]) -> int:
    cfg = parse_overrides(argv)
    check_keys(cfg, DP_KEYS, "dp")
    if "cycle" not in cfg or "initial_soc" not in cfg:
        raise ValueError("phev-marl dp needs cycle=NAME and initial_soc=VALUE (e.g. cycle=wltc initial_soc=0.28).")
    cyc = _cycles.load(cfg["cycle"])
    soc0 = as_float("initial_soc", cfg["initial_soc"])
    dp_cfg = dp_config_from_args(cfg)
    convergence = as_bool("convergence", cfg.get("convergence", "false"))
    vehicle = load_vehicle(cfg["vehicle"]) if "vehicle" in cfg else None  # ValueError naming the vehicles
    out = check_output(cfg.get("out", f"dp_{cfg['cycle']}_{soc0:g}"), "out", folder=True)  # before the solve
    res = solve_dp(cyc, soc0, dp_cfg, vehicle=vehicle)
    info = res.describe()
    if convergence:
        conv = convergence_check(cyc, soc0, dp_cfg, vehicle=vehicle)
        info.update({k: conv[k] for k in ("change_grid_pct", "change_actions_pct", "converged", "threshold_pct")})
    tr = res.result.trace
    fields = {"time_s": res.result.time_s, "u_mg1": res.u_mg1, "u_mg2": res.u_mg2, "soc_start": tr["soc_start"],
              "soc": tr["soc"], "fuel_rate_g_per_s": tr["fuel_rate_g_per_s"], "mode": tr["mode"],
              "eng_speed_rad_per_s": tr["eng_speed_rad_per_s"], "eng_torque_nm": tr["eng_torque_nm"],
              "p_batt_w": tr["p_batt_w"], "p_dem_w": tr["p_dem_w"]}
    np.savez(out / "trajectory.npz", **fields)
    with open(out / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(fields))
        for row in zip(*fields.values()):
            w.writerow([f"{float(v):.10g}" for v in row])
    (out / "dp.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    for k, v in info.items():
        print(f"{k:>28s}: {v:.6g}" if isinstance(v, float) else f"{k:>28s}: {v}")
    print(f"trajectory written to {out}/trajectory.npz and trajectory.csv")
    return 0
