"""Cost of ``render_mode="rgb_array"`` (a benchmark that prints figures, never a test).

    PYTHONPATH=. python benchmarks/bench_render.py [--steps 1128] [--repeats 5]

Drives ``phev_marl/MultiModePHEV-Joint-v0`` on the learning cycle with random actions drawn
beforehand, (a) without a render mode, (b) with ``render_mode="rgb_array"`` and ``render()`` after
every step (what ``RecordVideo`` does while it records), and prints the medians over ``--repeats``
runs of the time per step and the difference, the cost of one frame. The first ``render()`` of a
process (the static background and glyphs drawn by matplotlib) is timed on its own. State the
machine's load (``uptime``) beside the figures.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import gymnasium as gym
import numpy as np

import phev_marl  # noqa: F401  (registers the Gymnasium ids)

ENV_ID = "phev_marl/MultiModePHEV-Joint-v0"


def _run(env, actions: np.ndarray, render: bool) -> float:
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if render:
            env.render()
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - t0) / len(actions)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1128)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 2)).astype(np.float32)
    plain = gym.make(ENV_ID).unwrapped
    drawn = gym.make(ENV_ID, render_mode="rgb_array").unwrapped
    drawn.reset(seed=0)
    t0 = time.perf_counter()
    frame = drawn.render()
    first = time.perf_counter() - t0
    _run(plain, actions[:200], False)
    _run(drawn, actions[:200], True)
    t_plain = statistics.median(_run(plain, actions, False) for _ in range(args.repeats))
    t_drawn = statistics.median(_run(drawn, actions, True) for _ in range(args.repeats))
    print(f"load average {os.getloadavg()[0]:.2f}; frame {frame.shape} {frame.dtype}")
    print(f"first render() (matplotlib background + glyphs): {first * 1e3:.0f} ms")
    print(f"step without rendering:     {t_plain * 1e6:8.1f} us")
    print(f"step + render() every step: {t_drawn * 1e6:8.1f} us")
    print(f"one frame:                  {(t_drawn - t_plain) * 1e6:8.1f} us ({1.0 / (t_drawn - t_plain):.0f} frames/s)")


if __name__ == "__main__":
    main()
