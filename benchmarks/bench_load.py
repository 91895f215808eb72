"""Throughput quiet and under a competing load, in one invocation (a benchmark that prints figures, never a test).

    PYTHONPATH=. python benchmarks/bench_load.py [--load-factor 2] [--seconds 1.0] [--repeats 3] [--batch 4096]

Each path is timed quiet, then with ``load_factor x cores`` busy Python processes (a spin loop each,
started by this script and stopped by it) beside it, alternating quiet and loaded ``--repeats`` times so
that a drift of the machine's own load spreads over both; printed are the medians, the ratio
quiet / loaded (1 = unaffected by the load; a single-threaded path with a fair share of the cores,
``cores / (load_factor x cores + 1)``, reads ``load_factor x cores + 1`` over ``cores``, 2.5 at 2x on two
cores) and the load average at the start of each phase. The paths:

* the kernel, ``Simulator.step`` unchecked at N = ``--batch``, with numba's threads (as set; the
  parallel loop runs from ``kernel.PARALLEL_THRESHOLD`` vehicles on) and with one thread;
* ``simulate()`` of ``--batch`` vehicles on a 120 s piece of UDDS with a constant controller
  (``record="summary"``);
* ``ParallelEnv.step`` (N = 1) and the Single-v0 vector env at ``--batch`` vehicles.

The machine must be otherwise idle for the quiet figures to mean anything (the first line prints its
load average).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import numba
import numpy as np

import phev_marl.envs  # noqa: F401  (registers the Gymnasium ids)
from phev_marl import cycles
from phev_marl.envs import multimode_phev_v0
from phev_marl.sim import ConstantController, Simulator, StepOutput, simulate


def _load() -> str:
    with open("/proc/loadavg") as f:
        return f.read().split()[0]


def _rate(fn: Callable[[], int], seconds: float) -> float:
    """Units per second of ``fn`` (which returns the units it did) called for about ``seconds``."""
    fn()  # warm-up
    done, t0 = 0, time.perf_counter()
    while True:
        done += fn()
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return done / elapsed


def kernel_path(n: int, threads: int | None) -> Callable[[], int]:
    sim = Simulator()
    out = StepOutput(n)
    rng = np.random.default_rng(0)
    v, a = rng.uniform(0, 30, n), rng.uniform(-1.5, 1.5, n)
    u1, u2, soc = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0.25, 0.35, n)
    default = numba.get_num_threads()

    def run() -> int:
        numba.set_num_threads(default if threads is None else threads)
        try:
            for _ in range(10):
                sim.step(v, a, u1, u2, soc, out, check=False)
        finally:
            numba.set_num_threads(default)
        return 10 * n

    return run


def simulate_path(n: int) -> Callable[[], int]:
    cyc = cycles.load("udds").segment(0, 120)
    ctrl = ConstantController(0.0, 1.0)
    initial = np.full(n, 0.3)

    def run() -> int:
        simulate(ctrl, cyc, initial_soc=initial, record="summary")
        return n * cyc.n_steps

    return run


def parallel_env_path() -> Callable[[], int]:
    env = multimode_phev_v0.parallel_env()
    env.reset(seed=0)
    acts = [{"mg1": a[:1].copy(), "mg2": a[1:].copy()}
            for a in np.random.default_rng(0).uniform(-1, 1, (1000, 2)).astype(np.float32)]

    def run() -> int:
        for act in acts:
            env.step(act)
            if not env.agents:
                env.reset()
        return len(acts)

    return run


def vector_env_path(n: int) -> Callable[[], int]:
    import gymnasium as gym

    env = gym.make_vec("phev_marl/MultiModePHEV-Single-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    acts = list(np.random.default_rng(0).uniform(-1, 1, (8, n, 1)).astype(np.float32))

    def run() -> int:
        for act in acts:
            env.step(act)
        return len(acts) * n

    return run


def start_load(processes: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(processes)]


def stop_load(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--load-factor", type=float, default=2.0, help="busy processes per core")
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--batch", type=int, default=4096)
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    n_load = max(1, round(args.load_factor * cores))
    n = args.batch
    paths = {
        f"Simulator.step N={n}, numba threads ({numba.get_num_threads()})": kernel_path(n, None),
        f"Simulator.step N={n}, 1 thread": kernel_path(n, 1),
        f"simulate() N={n}, UDDS 120 s": simulate_path(n),
        "ParallelEnv.step (N=1)": parallel_env_path(),
        f"Single-v0 vector env N={n}": vector_env_path(n),
    }
    print(f"{cores} cores, {n_load} busy processes when loaded; load average at the start {_load()}; "
          f"{args.repeats} x {args.seconds} s per path and phase; units: vehicle-steps/s")
    quiet: dict[str, list[float]] = {k: [] for k in paths}
    loaded: dict[str, list[float]] = {k: [] for k in paths}
    loads: dict[str, list[str]] = {"quiet": [], "loaded": []}
    for _ in range(args.repeats):
        loads["quiet"].append(_load())
        for name, fn in paths.items():
            quiet[name].append(_rate(fn, args.seconds))
        procs = start_load(n_load)
        try:
            time.sleep(0.5)  # the spinners get going
            loads["loaded"].append(_load())
            for name, fn in paths.items():
                loaded[name].append(_rate(fn, args.seconds))
        finally:
            stop_load(procs)
        time.sleep(0.5)
    print(f"load average at the phases' starts: quiet {loads['quiet']}, loaded {loads['loaded']}")
    print(f"  {'path':<46} {'quiet':>12} {'loaded':>12} {'quiet/loaded':>13}")
    for name in paths:
        q, lo = statistics.median(quiet[name]), statistics.median(loaded[name])
        print(f"  {name:<46} {q:12.4g} {lo:12.4g} {q / lo:13.2f}")


if __name__ == "__main__":
    main()
