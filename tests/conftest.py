"""Settings of every test process: one thread for each thread pool.

The suite runs as two pytest-xdist workers on two cores (the README's test command). Each pool left
at its default, one thread a core, would spin against the other worker's (numba's OpenMP threads,
numpy's OpenBLAS threads and torch's; phev_marl/threads.py): two processes with two spinning threads
each on two cores run several times slower than with one thread each. The variables are set before
numpy, numba or torch load in this process and reach every subprocess a test starts, where
``trainer.num_threads=auto`` also resolves to one thread (it never exceeds ``OMP_NUM_THREADS``).
A test that needs more threads asks for them.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_configure(config) -> None:
    import torch  # noqa: F401  (set_threads sets torch's pool only where torch is imported)

    import phev_marl

    phev_marl.set_threads(1)
