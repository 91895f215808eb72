"""Simulator throughput: vehicle-steps per second of the batched kernel, and of ``Simulator.step``.

    python benchmarks/bench_sim.py [--repeats 7] [--seconds 0.1] [--simulate-repeats 5] [--simulate-only]

Prints the median over repeats for N = 1, 64, 4096, 65536 vehicles and three kinds of commands
(random, typical, and the ECMS/DP candidate grid; the header line says what each is), and a
plain-numpy baseline (the road-load sub-step alone over N random points, written as array
expressions) measured in the same run for scale. Then, at N = 4096, the kernel writing into a
field-major buffer (one contiguous row per field) against the package's vehicle-major buffer
(:func:`phev_marl.sim.kernel.output_buffer`), and their ratio.

The repeats are interleaved: repeat r of every configuration runs before repeat r + 1 of any, so
that a burst of load from elsewhere on a shared machine spreads over all rows instead of wiping out
one (each repeat lasts about ``--seconds``).

Last, whole drives: ``simulate()`` of 4096 vehicles on UDDS with a constant controller, recording every
field (``record="all"``, 1.6 GiB) against accumulating only the summaries (``record="summary"``),
medians of ``--simulate-repeats`` interleaved runs, and their ratio (``--simulate-only``: just these).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import numpy as np

from phev_marl import cycles
from phev_marl.control.base import action_grid
from phev_marl.sim import ConstantController, Simulator, StepOutput, simulate
from phev_marl.sim import kernel as K

KINDS = ("random", "typical", "grid")


def _commands(kind: str, n: int, rng: np.random.Generator, grid: tuple[np.ndarray, np.ndarray]):
    """(speed, accel, u_mg1, u_mg2, soc) for n vehicles; the grid's speed and accel are (1,) arrays
    that the step function moves along WLTC."""
    v, a, soc = rng.uniform(0, 35, n), rng.uniform(-2, 2, n), rng.uniform(0.2, 0.8, n)
    if kind == "random":
        return v, a, rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), soc
    if kind == "typical":
        return v, a, np.where(rng.uniform(size=n) < 1 / 3, 0.4, 0.0), np.ones(n), soc
    return np.zeros(1), np.zeros(1), np.resize(grid[0], n), np.resize(grid[1], n), np.full(n, 0.5)


def _stepper(step: Callable, kind: str, v, a, u1, u2, soc, wltc) -> Callable[[], None]:
    if kind != "grid":
        return lambda: step(v, a, u1, u2, soc)
    point = iter(range(10**15))

    def along_wltc() -> None:
        k = next(point) % wltc.n_steps
        v[0], a[0] = wltc.step_speed_mps[k], wltc.accel_mps2[k]
        step(v, a, u1, u2, soc)

    return along_wltc


def _calls_per_repeat(fn: Callable[[], None], seconds: float) -> int:
    fn()  # warm up (compilation, caches)
    t0, calls = time.perf_counter(), 0
    while time.perf_counter() - t0 < 0.2 * seconds:
        fn()
        calls += 1
    return max(3, int(calls * 5))


def _interleaved_medians(jobs: dict, repeats: int, seconds: float) -> dict:
    """jobs: key -> (fn, vehicles per call). Returns key -> median vehicle-steps/s."""
    calls = {key: _calls_per_repeat(fn, seconds) for key, (fn, _) in jobs.items()}
    rates: dict = {key: [] for key in jobs}
    for _ in range(repeats):
        for key, (fn, n) in jobs.items():
            t0 = time.perf_counter()
            for _ in range(calls[key]):
                fn()
            rates[key].append(n * calls[key] / (time.perf_counter() - t0))
    return {key: statistics.median(r) for key, r in rates.items()}


SIMULATE_N = 4096
RECORDS = ("all", "summary")


def _simulate_rates(sim: Simulator, repeats: int) -> dict[str, list[float]]:
    """record -> vehicle-steps/s of whole simulate() calls, the records alternating run by run."""
    udds = cycles.load("udds")
    soc0 = np.linspace(0.2, 0.8, SIMULATE_N)
    simulate(ConstantController(), udds, soc0[:K.PARALLEL_THRESHOLD], simulator=sim)  # compile: parallel loop, accumulator
    rates: dict[str, list[float]] = {rec: [] for rec in RECORDS}
    for _ in range(repeats):
        for rec in RECORDS:
            t0 = time.perf_counter()
            simulate(ConstantController(), udds, soc0, simulator=sim, record=rec)
            rates[rec].append(SIMULATE_N * udds.n_steps / (time.perf_counter() - t0))
    return rates


def _print_simulate(rates: dict[str, list[float]]) -> None:
    med = {rec: statistics.median(r) for rec, r in rates.items()}
    print(f"\nsimulate(ConstantController(), 'udds', N = {SIMULATE_N}) (veh-steps/s, median of "
          f"{len(rates['all'])} interleaved runs; all runs in brackets)")
    for rec in RECORDS:
        print(f"  record={rec!r:>9}: {med[rec]:>12,.0f}  [{', '.join(f'{r / 1e6:.1f} M' for r in rates[rec])}]")
    print(f"  ratio summary / all: {med['summary'] / med['all']:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=0.1, help="approximate length of one repeat")
    ap.add_argument("--simulate-repeats", type=int, default=5, help="whole simulate() runs per record mode")
    ap.add_argument("--simulate-only", action="store_true", help="only the simulate() section")
    args = ap.parse_args()
    sim = Simulator()
    if args.simulate_only:
        _print_simulate(_simulate_rates(sim, args.simulate_repeats))
        return
    rng = np.random.default_rng(0)
    wltc = cycles.load("wltc")
    grid = action_grid(21, 21)
    f0, f1, f2 = sim.vehicle.body.road_load_coefficients
    m = sim.vehicle.body.effective_mass_kg

    jobs: dict = {}
    for n in (1, 64, 4096, 65536):
        for kind in KINDS:
            v, a, u1, u2, soc = _commands(kind, n, rng, grid)
            out = StepOutput(n)
            jobs[n, kind, "kernel"] = (_stepper(lambda v, a, u1, u2, s, out=out: K.step_batch(
                sim.kp, v, a, u1, u2, s, out.buffer), kind, v, a, u1, u2, soc, wltc), n)
            jobs[n, kind, "checked"] = (_stepper(lambda v, a, u1, u2, s, out=out: sim.step(
                v, a, u1, u2, s, out), kind, v, a, u1, u2, soc, wltc), n)
        v_n, a_n = rng.uniform(0, 35, n), rng.uniform(-2, 2, n)

        def numpy_road_load(v_n=v_n, a_n=a_n):
            force = np.where(v_n > 0, f0 + f1 * v_n + f2 * v_n * v_n, 0.0) + m * a_n
            return force * 0.32, force * v_n

        jobs[n, "numpy"] = (numpy_road_load, n)
    n = 4096
    for kind in ("random", "typical"):
        v, a, u1, u2, soc = _commands(kind, n, rng, grid)
        for layout, buf in (("vehicle-major", K.output_buffer(n)), ("field-major", np.zeros((K.N_FIELDS, n)))):
            jobs["layout", kind, layout] = (
                lambda v=v, a=a, u1=u1, u2=u2, soc=soc, buf=buf: K.step_batch(sim.kp, v, a, u1, u2, soc, buf), n)

    rate = _interleaved_medians(jobs, args.repeats, args.seconds)

    print("commands: 'random' = uniform in [-1, 1]^2 at random speeds, accelerations and SoC (about 5 % of"
          " vehicles hit a battery limit and run the limiter's root finder); 'typical' = MG2 drives, a third"
          " of the vehicles charge in series; 'grid' = the 21 x 21 action grid tiled over N, all at one WLTC"
          " point per call (as ECMS and DP evaluate candidates), SoC 0.5")
    print(f"{'N':>7} {'commands':>9} {'kernel (veh-steps/s)':>22} {'Simulator.step checked':>24} "
          f"{'numpy road load only':>22}")
    for n in (1, 64, 4096, 65536):
        for kind in KINDS:
            print(f"{n:>7} {kind:>9} {rate[n, kind, 'kernel']:>22,.0f} {rate[n, kind, 'checked']:>24,.0f} "
                  f"{rate[n, 'numpy']:>22,.0f}")
    print(f"(threads: numba parallel loop from N = {K.PARALLEL_THRESHOLD}; medians of {args.repeats} interleaved "
          f"repeats of about {args.seconds} s)")
    print("\noutput layout at N = 4096 (kernel veh-steps/s; the field-major buffer compiles a second specialisation)")
    for kind in ("random", "typical"):
        vm, fm = rate["layout", kind, "vehicle-major"], rate["layout", kind, "field-major"]
        print(f"  {kind:>8}: vehicle-major {vm:,.0f}  field-major {fm:,.0f}  ratio {vm / fm:.2f}")
    _print_simulate(_simulate_rates(sim, args.simulate_repeats))


if __name__ == "__main__":
    main()
