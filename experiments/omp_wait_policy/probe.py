"""``benchmarks/bench_load.py`` with numba's OpenMP threads launched under a chosen wait policy.

    python experiments/omp_wait_policy/probe.py passive [--repeats 3]   # OMP_WAIT_POLICY=PASSIVE for numba only
    python experiments/omp_wait_policy/probe.py default [--repeats 3]   # numba's launch as it is
    NUMBA_THREADING_LAYER=workqueue python experiments/omp_wait_policy/probe.py default

``passive`` sets ``OMP_WAIT_POLICY=PASSIVE`` only around ``numba.np.ufunc.parallel._launch_threads()``
(a private numba function) and removes it again, so a torch imported later starts its own OpenMP
runtime with the default policy. The remaining arguments go to bench_load.py, which prints each
path's quiet and loaded throughput and their ratio. Run from the repository root; run the two
modes alternately, on an otherwise idle machine.
"""

from __future__ import annotations

import os
import runpy
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_load.py"


def main(argv: list[str]) -> None:
    if not argv or argv[0] not in ("passive", "default"):
        raise SystemExit(f"usage: {Path(__file__).name} passive|default [bench_load.py arguments]")
    if argv[0] == "passive":
        import numba.np.ufunc.parallel as parallel

        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"  # read once, when the OpenMP runtime starts
        parallel._launch_threads()
        del os.environ["OMP_WAIT_POLICY"]
    sys.argv = [str(BENCH), *argv[1:]]
    runpy.run_path(str(BENCH), run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
