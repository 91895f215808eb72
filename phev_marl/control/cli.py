"""``phev-marl compare`` and ``phev-marl dp``: Hydra-style ``key=value`` arguments.

    phev-marl compare methods=rule,ecms,aecms,dp cycles=learning,udds,wltc initial_socs=0.25,0.28,0.30 \\
        out=results/compare runs.multi_agent=RUN_DIR [dp.soc_step=1e-4 dp.n_u1=21 dp.n_u2=21 plots=true]
    phev-marl dp cycle=wltc initial_soc=0.28 [soc_step=1e-4 n_u1=21 n_u2=21 terminal=ge soc_tol=0
        credit_surplus=false convergence=false out=DIR]

Errors in the arguments are printed (no traceback) and the command exits with status 2.

Example:
    >>> parse_overrides(["methods=rule,ecms", "runs.multi_agent=/tmp/run", "plots=false"])
    {'methods': 'rule,ecms', 'runs': {'multi_agent': '/tmp/run'}, 'plots': 'false'}
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from phev_marl._cli_args import default, keys, parse_overrides

__all__ = ["compare_main", "dp_main", "parse_overrides"]

COMPARE_KEYS = keys("compare")
DP_KEYS = keys("dp")


def _list(value: Any) -> list[str]:
    s = str(value).strip().strip("[]")
    return [x.strip().strip("'\"") for x in s.split(",") if x.strip()]


def _float(name: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}.") from None


def _int(name: str, value: Any) -> int:
    try:
        return int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer, got {value!r}.") from None


def _bool(name: str, value: Any) -> bool:
    s = str(value).strip().lower()
    if s in ("1", "true", "yes", "on"):
        return True
    if s in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{name} must be true or false, got {value!r}.")


def _check_keys(cfg: dict[str, Any], allowed: set[str], command: str) -> None:
    unknown = sorted(set(cfg) - allowed)
    if unknown:
        raise ValueError(f"phev-marl {command}: unknown argument(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}.")


def _dp_config(cfg: dict[str, Any], prefix: str = ""):
    from phev_marl.control.dp import DPConfig

    kw: dict[str, Any] = {}
    if "soc_step" in cfg:
        kw["soc_step"] = _float(prefix + "soc_step", cfg["soc_step"])
    for k in ("n_u1", "n_u2"):
        if k in cfg:
            kw[k] = _int(prefix + k, cfg[k])
    if "terminal" in cfg:
        kw["terminal"] = str(cfg["terminal"])
    if "soc_tol" in cfg:
        kw["soc_tol"] = _float(prefix + "soc_tol", cfg["soc_tol"])
    if "credit_surplus" in cfg:
        kw["credit_surplus"] = _bool(prefix + "credit_surplus", cfg["credit_surplus"])
    if "prune" in cfg:
        kw["prune"] = _bool(prefix + "prune", cfg["prune"])
    return DPConfig(**kw)


def _run(fn, argv: list[str], command: str) -> int:
    try:
        return fn(argv)
    except ValueError as exc:
        print(f"phev-marl {command}: error: {exc}", file=sys.stderr)
        return 2


def compare_main(argv: list[str]) -> int:
    """``phev-marl compare``: write compare.csv, compare.md and plots (see the module docstring)."""
    return _run(_compare, argv, "compare")


def _compare(argv: list[str]) -> int:
    from phev_marl.control.compare import compare

    cfg = parse_overrides(argv)
    _check_keys(cfg, COMPARE_KEYS, "compare")
    methods = _list(cfg.get("methods", default("compare", "methods")))
    cycles = _list(cfg.get("cycles", default("compare", "cycles")))
    socs = [_float("initial_socs", x) for x in _list(cfg.get("initial_socs", default("compare", "initial_socs")))]
    runs = cfg.get("runs", {})
    if not isinstance(runs, dict):
        raise ValueError("runs must be given per method: runs.multi_agent=DIR runs.single_agent=DIR runs.joint=DIR.")
    dp_cfg = cfg.get("dp", {})
    if not isinstance(dp_cfg, dict):
        raise ValueError("dp must be given per field: dp.soc_step=1e-4 dp.n_u1=21 dp.n_u2=21.")
    _check_keys(dp_cfg, DP_KEYS - {"cycle", "initial_soc", "out", "convergence"}, "compare (dp.)")
    if "allow_unfinished" in cfg:
        _bool("allow_unfinished", cfg["allow_unfinished"])
    out = cfg.get("out", default("compare", "out"))
    rows = compare(methods, cycles, socs, out, runs=runs, dp_config=_dp_config(dp_cfg, "dp."),
                   plots=_bool("plots", cfg.get("plots", "true")), verbose=_bool("verbose", cfg.get("verbose", "true")))
    print((Path(out) / "compare.md").read_text())
    print(f"wrote {len(rows)} rows to {Path(out) / 'compare.csv'}")
    return 0


def dp_main(argv: list[str]) -> int:
    """``phev-marl dp``: print the DP optimum and save its trajectory (npz + csv + json) to ``out``."""
    return _run(_dp, argv, "dp")


def _dp(argv: list[str]) -> int:
    from phev_marl.control.compare import resolve_cycle
    from phev_marl.control.dp import convergence_check, solve_dp

    cfg = parse_overrides(argv)
    _check_keys(cfg, DP_KEYS, "dp")
    if "cycle" not in cfg or "initial_soc" not in cfg:
        raise ValueError("phev-marl dp needs cycle=NAME and initial_soc=VALUE (e.g. cycle=wltc initial_soc=0.28).")
    cyc = resolve_cycle(cfg["cycle"])
    soc0 = _float("initial_soc", cfg["initial_soc"])
    dp_cfg = _dp_config(cfg)
    res = solve_dp(cyc, soc0, dp_cfg)
    info = res.describe()
    if _bool("convergence", cfg.get("convergence", "false")):
        conv = convergence_check(cyc, soc0, dp_cfg)
        info.update({k: conv[k] for k in ("change_grid_pct", "change_actions_pct", "converged", "threshold_pct")})
    out = Path(cfg.get("out", f"dp_{cfg['cycle']}_{soc0:g}"))
    out.mkdir(parents=True, exist_ok=True)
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
