"""Simulator throughput: vehicle-steps per second of the batched kernel, and of ``Simulator.step``.

    python benchmarks/bench_sim.py [--repeats 7]

Prints the median over repeats for N = 1, 64, 4096, 65536 vehicles and three kinds of commands
(random, typical, and the ECMS/DP candidate grid; the header line says what each is), and a
plain-numpy baseline (the road-load sub-step alone over N random points, written as array
expressions) measured in the same run for scale. Then, at N = 4096, the kernel
writing into a field-major buffer (one contiguous row per field) against the package's vehicle-major
buffer (:func:`phev_marl.sim.kernel.output_buffer`), measured in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from phev_marl import cycles
from phev_marl.control.base import action_grid
from phev_marl.sim import Simulator, StepOutput
from phev_marl.sim import kernel as K


def _median_rate(fn, n_vehicles: int, steps: int, repeats: int) -> float:
    fn()  # warm up (compilation, caches)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        rates.append(n_vehicles * steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    sim = Simulator()
    rng = np.random.default_rng(0)
    print("commands: 'random' = uniform in [-1, 1]^2 at random speeds, accelerations and SoC (about 5 % of"
          " vehicles hit a battery limit and run the limiter's root finder); 'typical' = MG2 drives, a third"
          " of the vehicles charge in series; 'grid' = the 21 x 21 action grid tiled over N, all at one WLTC"
          " point per call (as ECMS and DP evaluate candidates), SoC 0.5")
    print(f"{'N':>7} {'commands':>9} {'kernel (veh-steps/s)':>22} {'Simulator.step checked':>24} "
          f"{'numpy road load only':>22}")
    wltc = cycles.load("wltc")
    g1, g2 = action_grid(21, 21)
    for n, kind in [(n, kind) for n in (1, 64, 4096, 65536) for kind in ("random", "typical", "grid")]:
        v = v_n = rng.uniform(0, 35, n)
        a = a_n = rng.uniform(-2, 2, n)
        soc = rng.uniform(0.2, 0.8, n)
        if kind == "random":
            u1, u2 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        elif kind == "typical":
            u1, u2 = np.where(rng.uniform(size=n) < 1 / 3, 0.4, 0.0), np.ones(n)
        else:
            u1, u2 = np.resize(g1, n), np.resize(g2, n)
            soc = np.full(n, 0.5)
        out = StepOutput(n)
        steps = max(5, min(20000, 2_000_000 // n))
        if kind == "grid":
            v, a = np.zeros(1), np.zeros(1)
            point = iter(range(10**12))

            def step_kernel():
                k = next(point) % wltc.n_steps
                v[0], a[0] = wltc.step_speed_mps[k], wltc.accel_mps2[k]
                K.step_batch(sim.kp, v, a, u1, u2, soc, out.buffer)

            def step_checked():
                k = next(point) % wltc.n_steps
                v[0], a[0] = wltc.step_speed_mps[k], wltc.accel_mps2[k]
                sim.step(v, a, u1, u2, soc, out)
        else:
            def step_kernel():
                K.step_batch(sim.kp, v, a, u1, u2, soc, out.buffer)

            def step_checked():
                sim.step(v, a, u1, u2, soc, out)
        kern = _median_rate(step_kernel, n, steps, args.repeats)
        checked = _median_rate(step_checked, n, max(5, steps // 4), args.repeats)
        f0, f1, f2 = sim.vehicle.body.road_load_coefficients
        m = sim.vehicle.body.effective_mass_kg

        def numpy_road_load():
            force = np.where(v_n > 0, f0 + f1 * v_n + f2 * v_n * v_n, 0.0) + m * a_n
            return force * 0.32, force * v_n

        base = _median_rate(numpy_road_load, n, steps, args.repeats)
        print(f"{n:>7} {kind:>9} {kern:>22,.0f} {checked:>24,.0f} {base:>22,.0f}")
    print(f"(threads: numba parallel loop above N = {K.PARALLEL_THRESHOLD}; medians of {args.repeats} repeats)")
    print("\noutput layout at N = 4096 (kernel veh-steps/s; the field-major buffer compiles a second specialisation)")
    n = 4096
    for kind in ("random", "typical"):
        v, a = rng.uniform(0, 35, n), rng.uniform(-2, 2, n)
        if kind == "random":
            u1, u2 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        else:
            u1, u2 = np.where(rng.uniform(size=n) < 1 / 3, 0.4, 0.0), np.ones(n)
        soc = rng.uniform(0.2, 0.8, n)
        rates = {}
        for layout, buf in (("vehicle-major", K.output_buffer(n)), ("field-major", np.zeros((K.N_FIELDS, n)))):
            rates[layout] = _median_rate(lambda: K.step_batch(sim.kp, v, a, u1, u2, soc, buf), n, 500, args.repeats)
        print(f"  {kind:>8}: vehicle-major {rates['vehicle-major']:,.0f}  field-major {rates['field-major']:,.0f}"
              f"  ratio {rates['vehicle-major'] / rates['field-major']:.2f}")


if __name__ == "__main__":
    main()
