"""The rule-based and DP rows of the trainer's end-of-run table, and the same-SoC gap to DP.

Torch-free (the control and sim layers only), so :class:`BaselineWorker` can compute the rows in a
spawned process while the agents train: they depend only on the test cycles, the initial SoC and the
vehicle, not on the policy, and took about 4 s at the end of every ``phev-marl train`` (two DP
solves and the rule-based controller's two same-SoC DP solves; docs/training.md, Performance). The
worker runs numba on one thread beside the training.

Example:
    >>> rows, gaps = baseline_rows(["udds"], 0.28, "immd_phev", ("soc_end",))  # doctest: +SKIP
    >>> sorted(rows), list(gaps)  # doctest: +SKIP
    (['DP optimum', 'rule-based'], ['udds'])
"""

from __future__ import annotations

import multiprocessing
from typing import Any, Sequence

from phev_marl._signals import children_ignore_sigint
from phev_marl.control import RuleBasedController, dp_fuel_to_end_soc, solve_dp
from phev_marl.sim import simulate
from phev_marl.sim.core import Simulator
from phev_marl.sim.metrics import gap_to_optimum_pct
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.threads import foreign_start_method  # re-exported: the worker checks it before it starts

__all__ = ["BaselineWorker", "Rows", "baseline_rows", "foreign_start_method", "same_soc_gaps"]

Rows = dict[str, dict[str, dict[str, float]]]
"""Method -> cycle -> summary metric -> value (the rows of the end-of-run table)."""


def same_soc_gaps(per_cycle: dict[str, dict[str, float]], soc0: float, simulator: Any) -> dict[str, float]:
    """The same-SoC gap to DP per cycle, %: raw fuel with starts against the DP optimum from ``soc0`` to
    the method's own end SoC (docs/metrics.md, ``gap_to_dp_same_soc_pct``). NaN where the DP finds no
    action sequence that ends at that SoC (e.g. a policy that charged to the window's edge faster than
    the DP's action grid can): the gap is not defined there."""
    out: dict[str, float] = {}
    for c, m in per_cycle.items():
        try:
            dp = dp_fuel_to_end_soc(c, soc0, m["soc_end"], simulator=simulator)
        except ValueError:  # no DP path to that end SoC
            out[c] = float("nan")
            continue
        out[c] = float(gap_to_optimum_pct(m["fuel_total_l_per_100km"], dp))
    return out


def baseline_rows(cycles: Sequence[str], soc0: float, vehicle_name: str, keys: Sequence[str]
                  ) -> tuple[Rows, dict[str, float]]:
    """Rule-based and DP on each cycle from ``soc0`` (their summaries' ``keys``), and the rule-based
    controller's same-SoC gap to DP per cycle."""
    sim = Simulator(load_vehicle(vehicle_name))
    pick = lambda summary: {k: float(summary[k]) for k in keys}  # noqa: E731
    rule = {c: dict(simulate(RuleBasedController(), c, soc0, simulator=sim).summary) for c in cycles}
    rows: Rows = {"rule-based": {c: pick(s) for c, s in rule.items()},
                  "DP optimum": {c: pick(solve_dp(c, soc0, simulator=sim).result.summary) for c in cycles}}
    return rows, same_soc_gaps(rule, soc0, sim)


def _work(conn: Any, cycles: list[str], soc0: float, vehicle_name: str, keys: list[str]) -> None:
    import numba

    numba.set_num_threads(1)  # beside the training, not against it
    try:
        conn.send(("ok", baseline_rows(cycles, soc0, vehicle_name, keys)))
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which computes the rows itself
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


class BaselineWorker:
    """:func:`baseline_rows` in a spawned daemon process, started now; :meth:`result` collects it.

    Where the process cannot start (e.g. inside a daemonic worker), or fails, :meth:`result` returns
    None with the reason in :attr:`error`, and the caller computes the rows itself. Inside a process
    whose start method is not the standard library's (a joblib/loky worker of Hydra's joblib
    launcher: a spawned child could not set it up and would die with a traceback) it starts nothing.
    """

    def __init__(self, cycles: Sequence[str], soc0: float, vehicle_name: str, keys: Sequence[str]) -> None:
        self.error: str | None = None
        self._proc = None
        method = foreign_start_method()
        if method is not None:
            self.error = f"not started inside a process whose start method is {method!r} (e.g. a joblib worker)"
            return
        try:
            ctx = multiprocessing.get_context("spawn")
            self._recv, send = ctx.Pipe(duplex=False)
            self._proc = ctx.Process(target=_work, args=(send, list(cycles), float(soc0), str(vehicle_name),
                                                         list(keys)), daemon=True, name="phev-marl-baselines")
            with children_ignore_sigint():  # Ctrl-C reaches the process group: the parent stops the worker
                self._proc.start()
            send.close()
        except Exception as exc:  # noqa: BLE001 - any failure to start: the rows are computed in process
            self.error = f"could not start the worker: {type(exc).__name__}: {exc}"
            self._proc = None

    def result(self) -> tuple[Rows, dict[str, float]] | None:
        """The rows and the rule-based gaps (waits for the worker), or None (see :attr:`error`)."""
        if self._proc is None:
            return None
        try:
            status, payload = self._recv.recv()
        except (EOFError, OSError) as exc:
            status, payload = "error", f"the worker ended without a result ({type(exc).__name__})"
        finally:
            self._proc.join()
            self._proc = None
        if status != "ok":
            self.error = str(payload)
            return None
        return payload

    def stop(self) -> None:
        """End the worker now (a run that stops early needs no baselines)."""
        if self._proc is not None:
            self._proc.terminate()
            self._proc.join()
            self._proc = None
