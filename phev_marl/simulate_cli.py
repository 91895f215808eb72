"""``phev-marl simulate``: drive a cycle with a simple controller and print the summary.

    phev-marl simulate cycle=udds initial_soc=0.3 controller=thermostat
    phev-marl simulate cycle=udds initial_soc=0.3 initial_engine_temp_c=25   # a cold start
"""

from __future__ import annotations

import sys

from phev_marl import cycles
from phev_marl._cli_args import COMMAND_ARGS, as_float, parse_overrides
from phev_marl.sim import ConstantController, ThermostatController, load_vehicle, simulate

_KEYS = {name: arg.default for name, arg in COMMAND_ARGS["simulate"].items()}


def main(argv: list[str]) -> int:
    try:
        args = {**_KEYS, **parse_overrides(argv, _KEYS, "cycle=udds initial_soc=0.3")}
        soc = as_float("initial_soc", args["initial_soc"])
        name = args["cycle"]
        cyc = cycles.load(name)
        kinds = {"thermostat": ThermostatController, "ev": lambda: ConstantController(0.0, 1.0)}
        if args["controller"] not in kinds:
            raise ValueError(f"controller must be one of {sorted(kinds)}, got {args['controller']!r}")
        temps = {key: None if args[key] is None else as_float(key, args[key])
                 for key in ("initial_engine_temp_c", "ambient_temp_c")}
        res = simulate(kinds[args["controller"]](), cyc, soc, vehicle=load_vehicle(args["vehicle"]), **temps)
    except ValueError as exc:
        print(f"phev-marl simulate: {exc}", file=sys.stderr)
        return 2
    s = res.summary
    print(f"cycle {cyc.name}: {cyc.distance_km:.3f} km, {cyc.n_steps} s; controller {args['controller']}")
    rows = [
        ("fuel", f"{s['fuel_g']:.1f} g"),
        *([("engine temperature end", f"{res.trace['eng_temp_c'][-1]:.1f} C")]
          if temps["initial_engine_temp_c"] is not None else []),
        ("fuel (raw)", f"{s['fuel_l_per_100km']:.3f} L/100 km"),
        ("fuel (SoC-corrected)", f"{s['fuel_corrected_l_per_100km']:.3f} L/100 km"),
        ("SoC start -> end", f"{s['soc_initial']:.4f} -> {s['soc_end']:.4f} (error {s['soc_error_pct']:.2f} %)"),
        ("modes EV/series/parallel", f"{s['mode_share_ev']:.1%} / {s['mode_share_series']:.1%} / {s['mode_share_parallel']:.1%}"),
        ("engine starts", str(s["engine_starts"])),
        ("shortfall steps", str(s["shortfall_steps"])),
        ("clamped steps", str(s["clamp_count"])),
        ("energy residual", f"{s['energy_residual_j']:.3e} J"),
    ]
    for label, value in rows:
        print(f"  {label:<26} {value}")
    return 0
