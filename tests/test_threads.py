"""phev_marl.set_threads and the thread count rules (phev_marl/threads.py, the base layer)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from phev_marl import threads

ROOT = Path(__file__).resolve().parents[1]
_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def _run(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], env=_ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_set_threads_loads_on_use_and_sets_torch_only_where_it_is_imported() -> None:
    """``import phev_marl`` stays bare; ``phev_marl.set_threads(1)`` sets numba and numpy's BLAS without
    importing torch, and torch too once the process has imported it."""
    out = _run("import sys, phev_marl\n"
               "assert not {'numba', 'threadpoolctl', 'phev_marl.threads'} & set(sys.modules)\n"
               "phev_marl.set_threads(1)\n"
               "import numba\n"
               "from threadpoolctl import threadpool_info\n"
               "assert 'torch' not in sys.modules and numba.get_num_threads() == 1\n"
               "assert all(d['num_threads'] == 1 for d in threadpool_info() if d['user_api'] == 'blas')\n"
               "import torch\n"
               "torch.set_num_threads(2)\n"
               "phev_marl.set_threads(1)\n"
               "print(torch.get_num_threads())")
    assert out == "1"


def test_set_threads_rejects_counts_outside_the_cores(monkeypatch) -> None:
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert threads.available_cores() == 1
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 1\], got 2; at most the 1 core"):
        threads.set_threads(2)
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 1\], got 0"):
        threads.set_threads(0)
    with pytest.raises(ValueError, match=r"got 1\.5 \(float\)"):
        threads.set_threads(1.5)  # type: ignore[arg-type]


def test_auto_is_one_thread_on_one_core(monkeypatch) -> None:
    monkeypatch.delenv("SUBMITIT_LOCAL_JOB_ID", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert threads.resolve_threads("auto") == 1
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    assert threads.resolve_threads("auto") == threads.AUTO_THREADS


@pytest.mark.parametrize(("omp", "expected"), [("1", 1), ("8", None), ("", None), ("junk", None), ("0", None)])
def test_auto_never_exceeds_omp_num_threads(monkeypatch, omp, expected) -> None:
    monkeypatch.delenv("SUBMITIT_LOCAL_JOB_ID", raising=False)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", omp)
    assert threads.resolve_threads("auto") == (expected or threads.AUTO_THREADS)
    assert threads.resolve_threads(2) == 2  # an explicit count is the user's
