"""Steps per second of the envs (a benchmark that prints figures, never a test).

    PYTHONPATH=. python benchmarks/bench_env.py [--steps 20000] [--repeats 5] [--torchrl-steps 2000] [--batch 1024]

Figures are medians over ``--repeats`` timed runs on the learning cycle with uniform random actions
drawn beforehand (the env's cost, not the sampler's), resetting at every end of cycle:

* ``ParallelEnv.step``: ``multimode_phev_v0.parallel_env()`` (target >= 100 k steps/s on a quiet 2-core machine);
* ``ParallelEnv.step + space.sample``: the same with ``action_space(agent).sample()`` each step;
* the two Gymnasium envs, unwrapped and through ``gymnasium.make`` (passive checker, order enforcing);
* ``Simulator.step`` alone (N = 1), the floor set by the physics call;
* the batched views at N = ``--batch`` vehicles, in vehicle-steps per second: the Single-v0 vector env
  (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) and the native batched TorchRL
  env's ``step`` (``make_torchrl_env("multi", num_envs=N)``, if torchrl is installed);
* TorchRL ``PettingZooWrapper`` (``ALL_IN_ONE_GROUP``) ``rollout`` steps per second, if torchrl is installed.

Every row's median and the load average (``/proc/loadavg``) at the start are printed: figures taken
beside other work are not the env's speed. ``--clock cpu`` times by the process's CPU time
(``time.process_time``, all its threads) instead of the wall clock: steps per CPU-second, which a
competing load changes much less than the wall-clock rate (a multi-threaded path reads lower than its
wall-clock rate on an idle machine).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import phev_marl.envs  # noqa: F401  (registers the Gymnasium ids)
from phev_marl.envs import MultiModePHEVJointEnv, MultiModePHEVSingleEnv, multimode_phev_v0
from phev_marl.sim import Simulator, StepOutput


_CLOCK = time.perf_counter  # --clock cpu: time.process_time


def _median_rate(run, steps: int, repeats: int) -> float:
    run(min(steps, 2000))  # warm-up (numba dispatch, caches)
    rates = []
    for _ in range(repeats):
        t0 = _CLOCK()
        run(steps)
        rates.append(steps / (_CLOCK() - t0))
    return statistics.median(rates)


def bench_parallel(steps: int, repeats: int, sample: bool) -> float:
    env = multimode_phev_v0.parallel_env()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{"mg1": a[:1].copy(), "mg2": a[1:].copy()} for a in rng.uniform(-1, 1, (steps, 2)).astype(np.float32)]
    spaces = [env.action_space("mg1"), env.action_space("mg2")]

    def run(n: int) -> None:
        for i in range(n):
            if sample:
                a = {"mg1": spaces[0].sample(), "mg2": spaces[1].sample()}
            else:
                a = acts[i]
            env.step(a)
            if not env.agents:
                env.reset()

    return _median_rate(run, steps, repeats)


def bench_gym(env, n_actions: int, steps: int, repeats: int) -> float:
    env.reset(seed=0)
    acts = list(np.random.default_rng(0).uniform(-1, 1, (steps, n_actions)).astype(np.float32))

    def run(n: int) -> None:
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(acts[i])
            if terminated or truncated:
                env.reset()

    return _median_rate(run, steps, repeats)


def bench_simulator(steps: int, repeats: int) -> float:
    sim = Simulator()
    out = StepOutput(1)
    v, a, u1, u2, soc = np.array([15.0]), np.array([0.5]), np.array([0.2]), np.array([1.0]), np.array([0.3])

    def run(n: int) -> None:
        for _ in range(n):
            sim.step(v, a, u1, u2, soc, out, check=False)

    return _median_rate(run, steps, repeats)


def bench_vector(n: int, steps: int, repeats: int) -> float:
    """Single-v0 vector env of ``n`` vehicles: vehicle-steps per second (auto-resets included)."""
    import gymnasium as gym

    env = gym.make_vec("phev_marl/MultiModePHEV-Single-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    acts = list(np.random.default_rng(0).uniform(-1, 1, (8, n, 1)).astype(np.float32))

    def run(m: int) -> None:
        for i in range(m):
            env.step(acts[i % 8])

    calls = max(steps // n, 20)
    return _median_rate(run, calls, repeats) * n


def bench_torchrl_batched(n: int, steps: int, repeats: int) -> float | None:
    """The native batched TorchRL env (two agents, ``n`` vehicles) stepped with random actions:
    vehicle-steps per second."""
    try:
        import torch
        from phev_marl.envs import make_torchrl_env
    except ImportError:
        return None
    env = make_torchrl_env("multi", num_envs=n, seed=0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand((n, 2, 1), generator=gen) * 2 - 1 for _ in range(8)]

    def run(m: int) -> None:
        nonlocal td
        for i in range(m):
            td.set(("agents", "action"), actions[i % 8])
            td = env.step_and_maybe_reset(td)[1]

    calls = max(steps // n, 20)
    return _median_rate(run, calls, repeats) * n


def bench_torchrl(steps: int, repeats: int) -> float | None:
    try:
        import torch  # noqa: F401
        from torchrl.envs import PettingZooWrapper
        from torchrl.envs.utils import MarlGroupMapType
    except ImportError:
        return None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(multimode_phev_v0.parallel_env(), group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
                                categorical_actions=False, seed=0)

    def run(n: int) -> None:
        env.rollout(n, break_when_any_done=False)

    return _median_rate(run, steps, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--torchrl-steps", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=1024, help="vehicles of the batched views' rows")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall: time.perf_counter; cpu: the process's CPU time (time.process_time)")
    args = parser.parse_args()
    global _CLOCK
    _CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    import gymnasium as gym

    rows = [
        ("Simulator.step (N=1, physics only)", bench_simulator(args.steps, args.repeats)),
        ("ParallelEnv.step (random actions)", bench_parallel(args.steps, args.repeats, sample=False)),
        ("ParallelEnv.step + action_space.sample()", bench_parallel(args.steps, args.repeats, sample=True)),
        ("Single-v0 step (unwrapped)", bench_gym(MultiModePHEVSingleEnv(), 1, args.steps, args.repeats)),
        ("Joint-v0 step (unwrapped)", bench_gym(MultiModePHEVJointEnv(), 2, args.steps, args.repeats)),
        ("Single-v0 step (gymnasium.make)", bench_gym(gym.make("phev_marl/MultiModePHEV-Single-v0"), 1,
                                                      args.steps, args.repeats)),
        ("Joint-v0 step (gymnasium.make)", bench_gym(gym.make("phev_marl/MultiModePHEV-Joint-v0"), 2,
                                                     args.steps, args.repeats)),
    ]
    n = args.batch
    rows.append((f"Single-v0 vector env (N={n}), vehicle-steps", bench_vector(n, 50 * args.steps, args.repeats)))
    batched = bench_torchrl_batched(n, 50 * args.steps, args.repeats)
    rows.append((f"batched TorchRL env step (N={n}), vehicle-steps", float("nan") if batched is None else batched))
    torchrl_rate = bench_torchrl(args.torchrl_steps, args.repeats)
    rows.append(("TorchRL PettingZooWrapper rollout (ALL_IN_ONE_GROUP)",
                 float("nan") if torchrl_rate is None else torchrl_rate))
    unit = "steps per CPU-second" if args.clock == "cpu" else "steps/s"
    print(f"{unit}, median of {args.repeats} runs; {args.steps} env steps ({args.torchrl_steps} for TorchRL, "
          f"{50 * args.steps} vehicle-steps batched); load average {load} at the start")
    for name, rate in rows:
        text = "not installed" if rate != rate else f"{rate:10.0f} steps/s  ({1e6 / rate:7.2f} us/step)"
        print(f"  {name:<54} {text}")


if __name__ == "__main__":
    main()
