"""CPU threads of the simulator, numpy's BLAS and (when loaded) torch: how many to use, and setting them.

The simulator's numba kernel, numpy's BLAS and torch each start their own thread pool, by default one
thread per core. Beside an RL library that trains on the same cores, those pools spin against each
other: Stable-Baselines3's SAC on our Gymnasium env took 707 s with the default threads on a loaded
2-core machine, 81 s after ``set_threads(1)``. Call :func:`set_threads` once, after importing torch
(docs/integrations.md, Threads). ``phev-marl train`` calls it with ``trainer.num_threads``.

Base layer: numpy, numba and threadpoolctl only. torch is set only if the process has already
imported it (``sys.modules``); this module never imports it.

Example:
    >>> import phev_marl
    >>> phev_marl.set_threads(1)
    >>> resolve_threads(1), resolve_threads("auto") in (1, 2)
    (1, True)
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from typing import Any

import numba
from threadpoolctl import threadpool_limits

from phev_marl._validate import integer

__all__ = ["AUTO_THREADS", "available_cores", "check_threads", "foreign_start_method", "resolve_threads",
           "set_threads"]

AUTO_THREADS = 2
"""Threads ``trainer.num_threads=auto`` uses where it may: two. One update of the default run (batch
1024, 3 x 64 networks) took 9.1 ms on two threads against 13.4 ms on one on the 2-core development
machine (``benchmarks/bench_update.py --batches 1024 --threads 1,2``) (the whole default run: 115 s
against 168 s wall, the same run to the last bit there; docs/training.md, Performance); more threads
gain little on these small matrices."""


def available_cores() -> int:
    """The cores this process may run on: ``os.sched_getaffinity`` (a Slurm job's or ``taskset``'s
    allocation), or ``os.cpu_count()`` where the platform has no affinity (not Linux)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_threads(name: str, value: Any, *, hint: str = "", error: type[ValueError] = ValueError) -> int:
    """``value`` as a thread count: an integer from 1 to :func:`available_cores`, or ``error`` naming
    ``name`` (``hint`` appended to its message). More threads than cores only make the pools wait on each
    other (``trainer.num_threads=10000`` drove a 2-core machine to a load average of 900)."""
    cores = available_cores()
    return integer(name, value, low=1, high=cores, error=error,
                   hint=f"at most the {cores} core(s) this process may use (os.sched_getaffinity)"
                   + (f", {hint}" if hint else ""))


def foreign_start_method() -> str | None:
    """The start method of this process where the standard library does not know it (``"loky"`` in a
    job of Hydra's joblib launcher), else None. Such a process cannot start a spawned child (it would
    die with a traceback), and its sibling jobs share the machine's cores."""
    method = multiprocessing.get_start_method(allow_none=True)
    return None if method in (None, *multiprocessing.get_all_start_methods()) else str(method)


def resolve_threads(value: Any) -> int:
    """The thread count ``trainer.num_threads`` asks for: an integer as given, or for ``"auto"``
    :data:`AUTO_THREADS`, but 1 where the process may use fewer than two cores
    (:func:`available_cores`) or is a job of a launcher that runs its jobs side by side on this
    machine: Hydra's joblib launcher (a loky worker) or ``submitit_local`` (``SUBMITIT_LOCAL_JOB_ID`` set);
    and never more than ``OMP_NUM_THREADS`` where the environment sets it.

    Two processes with two spinning OpenMP threads each on two cores run 5x slower than with one
    thread each (measured: 160 s of updates against 24 s for the same 128 episodes), so jobs that share
    the cores want one thread each.

    Example:
        >>> resolve_threads(3), resolve_threads("auto") in (1, 2)
        (3, True)
    """
    if str(value) != "auto":
        return int(value)
    side_by_side = foreign_start_method() is not None or "SUBMITIT_LOCAL_JOB_ID" in os.environ
    n = 1 if available_cores() < AUTO_THREADS or side_by_side else AUTO_THREADS
    return min(n, _omp_num_threads() or n)


def _omp_num_threads() -> int | None:
    """``OMP_NUM_THREADS`` where it is set to a positive integer (a job scheduler's, a test runner's or
    the user's cap on every OpenMP pool of the process), else None."""
    try:
        value = int(os.environ.get("OMP_NUM_THREADS", ""))
    except ValueError:
        return None
    return value if value > 0 else None


def set_threads(n: int) -> None:
    """Use ``n`` CPU threads for the simulator's numba kernel, numpy's BLAS and torch (if imported).

    What to call beside another RL library (Stable-Baselines3, Tianshou ...) that trains on our envs:
    ``phev_marl.set_threads(1)`` after ``import torch``, for one process a core; more only for large
    networks on an otherwise idle machine.

    numba first: launching its OpenMP threading layer resets the OpenMP thread count that torch
    shares (measured: torch went from 1 to 2 threads, and a 2-thread update on a loaded 2-core machine
    ran 10-20 times slower than on one thread). numpy's BLAS (the validation's ``NumpyActor``) is
    limited through threadpoolctl: with its default two OpenBLAS threads the updates of a 192-episode
    run took 30.2-30.7 s, with one 26.8-29.0 s (docs/training.md, Performance). torch also flushes
    denormal floats to zero.

    Args:
        n: threads, from 1 to the cores this process may use (:func:`available_cores`).

    Raises:
        ValueError: ``n`` is not an integer in that range.
    """
    n = check_threads("n", n)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    torch = sys.modules.get("torch")  # set only where the process uses it; never imported here
    if torch is not None:
        torch.set_num_threads(n)
    threadpool_limits(limits=n, user_api="blas")  # applies now and stays (no context manager)
    if torch is not None:
        # Denormal floats appear in the trained networks (Adam's moments, small weights) and slow every
        # CPU matmul down: one update of a trained two-agent DDPG at batch 1024 took 157-196 ms, 14-17
        # ms with denormals flushed to zero (measured on a checkpoint of the default run).
        torch.set_flush_denormal(True)
