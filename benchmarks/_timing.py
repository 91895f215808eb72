"""Shared by the benchmarks: a controller wrapper that records the wall time of each decision."""

from __future__ import annotations

import time


class TimedController:
    """Wraps a ``simulate`` controller and records the wall time of each decision (a whole controller
    step) in ``times`` (s), restarted at every ``reset``."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.times: list[float] = []

    def reset(self, n, cycle, vehicle) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset(n, cycle, vehicle)
        self.times = []

    def __call__(self, obs):
        t0 = time.perf_counter()
        out = self.inner(obs)
        self.times.append(time.perf_counter() - t0)
        return out
