"""TensorBoard logging (through TorchRL's ``TensorboardLogger``), evaluation figures and tables.

:class:`RunLogger` wraps :class:`torchrl.record.loggers.TensorboardLogger` with what a resumable run
needs: a ``purge_step`` (events at or after the resumed episode that an interrupted run wrote after
its last checkpoint are hidden, so the logs have no duplicates), a flush per episode (a killed run
keeps what it logged), hparams from the flattened config in the run's own event files with the
final evaluation metrics declared (:meth:`RunLogger.hparams`), and figures.
:func:`validation_scalars` sums a validation up (means over its cases; each case only with
``logger.per_case_scalars``); :func:`quiet_torchrl` keeps TorchRL's INFO lines out of a run's output.

Example:
    >>> import tempfile
    >>> log = RunLogger(tempfile.mkdtemp(), "tb")
    >>> log.scalars({"train/reward/mg1": -1.0}, step=1)
    >>> log.flush()
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from phev_marl.sim.metrics import REPORTED_FUEL
from phev_marl.sim.params import RPM_PER_RAD_PER_S

__all__ = ["RunLogger", "eval_figure", "quiet_torchrl", "summary_table", "validation_scalars"]


def quiet_torchrl(verbose: Any = False) -> None:
    """Raise the ``torchrl`` logger to WARNING: TorchRL writes its INFO records (such as "Initialized
    LazyTensorStorage ...") in colour to stdout with a handler of its own, so they would land in a
    run's output and log. Left alone when ``verbose`` asks for them (Hydra's ``hydra.verbose``:
    ``true``, ``torchrl`` or a list naming it) or ``RL_LOGGING_LEVEL`` sets TorchRL's level."""
    names = [verbose] if isinstance(verbose, str) else list(verbose) if isinstance(verbose, Sequence) else []
    if verbose is True or "torchrl" in [str(n) for n in names] or "RL_LOGGING_LEVEL" in os.environ:
        return
    logging.getLogger("torchrl").setLevel(logging.WARNING)


def validation_scalars(cases: Mapping[str, Mapping[str, float]], per_case: bool = False,
                       prefix: str = "val") -> dict[str, float]:
    """The TensorBoard scalars of one validation: ``<prefix>/mean/<metric>``, each metric's mean over
    the cases (``{case: {metric: value}}``), and with ``per_case`` every case's own
    ``<prefix>/<case>/<metric>`` (``logger.per_case_scalars``: 7 x cycles x SoCs tags)."""
    metrics = list(dict.fromkeys(k for m in cases.values() for k in m))
    out = {f"{prefix}/mean/{k}": float(np.mean([m[k] for m in cases.values() if k in m])) for k in metrics}
    if per_case:
        out.update({f"{prefix}/{case}/{k}": v for case, m in cases.items() for k, v in m.items()})
    return out


class RunLogger:
    """Scalars, hparams and figures of one run in ``<run_dir>/<subdir>`` (TensorBoard event files).

    Args:
        run_dir: the run directory.
        subdir: the sub-folder for the event files (``logger.log_dir``).
        purge_step: on resume, the first step this process logs; earlier files' events at or after it
            are dropped by TensorBoard's readers.
        enabled: ``False`` makes every call a no-op (``logger.backend=none``).
    """

    def __init__(self, run_dir: str | Path, subdir: str = "tb", purge_step: int | None = None,
                 enabled: bool = True) -> None:
        self.enabled = enabled
        self.log_dir = Path(run_dir) / subdir
        self._tb: Any = None
        self._session_end: Any = None
        if not enabled:
            return
        from torchrl.record.loggers import TensorboardLogger

        class _Logger(TensorboardLogger):
            """TorchRL's TensorBoard logger with a purge step for resumed runs."""

            def _create_experiment(self):  # noqa: ANN202
                from torch.utils.tensorboard import SummaryWriter

                return SummaryWriter(log_dir=str(Path(self.log_dir) / self.exp_name), purge_step=purge_step)

        self._tb = _Logger(exp_name=subdir, log_dir=str(run_dir))

    @property
    def experiment(self) -> Any:
        """The underlying ``torch.utils.tensorboard.SummaryWriter`` (None when disabled)."""
        return None if self._tb is None else self._tb.experiment

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        """Log each ``name -> value`` at ``step`` (non-finite values are logged as they are)."""
        if self._tb is None:
            return
        for name, value in values.items():
            self._tb.log_scalar(name, float(value), step=step)

    def hparams(self, flat_config: Mapping[str, Any], metrics: Sequence[str] = (), resumed: bool = False) -> None:
        """The flattened config as TensorBoard hparams of this run, with ``metrics`` as its HParams metrics.

        The hparams summaries go into this run's own event files (``<run_dir>/<subdir>``, beside the
        scalars; TorchRL's ``log_hparams`` and ``SummaryWriter.add_hparams`` write a separate
        ``<subdir>/<timestamp>`` run and declare no metrics), through
        :func:`torch.utils.tensorboard.summary.hparams`: the experiment (hparams and the metric
        infos, each metric a scalar tag of this run) and the session start now; the metric values and
        the session end (status success) come from :meth:`hparams_end`. A multirun's runs are then
        rows of one HParams table. A resumed run (``resumed=True``) keeps the start its first process
        wrote and only prepares the end.
        """
        if self._tb is None:
            return
        from torch.utils.tensorboard.summary import hparams

        exp, ssi, sei = hparams(dict(flat_config), {m: float("nan") for m in metrics})
        self._session_end = sei
        if not resumed:
            writer = self._tb.experiment._get_file_writer()
            writer.add_summary(exp)
            writer.add_summary(ssi)

    def hparams_end(self, values: Mapping[str, float | None], step: int) -> None:
        """Log the HParams metric values at ``step`` (``None``: not logged, a blank cell) and end the
        hparams session (status success) if :meth:`hparams` started one."""
        if self._tb is None:
            return
        self.scalars({k: v for k, v in values.items() if v is not None}, step)
        if self._session_end is not None:
            self._tb.experiment._get_file_writer().add_summary(self._session_end)
            self._session_end = None

    def figure(self, tag: str, fig: Any, step: int) -> None:
        """A matplotlib figure (closed afterwards)."""
        if self._tb is None:
            import matplotlib.pyplot as plt

            plt.close(fig)
            return
        self._tb.experiment.add_figure(tag, fig, global_step=step, close=True)

    def flush(self) -> None:
        """Write pending events to disk."""
        if self._tb is not None:
            self._tb.experiment.flush()

    def close(self) -> None:
        """Flush and close the event file."""
        if self._tb is not None:
            self._tb.experiment.close()
            self._tb = None


def eval_figure(trace: Mapping[str, np.ndarray], vehicle: Any, title: str) -> Any:
    """The evaluation figure: SoC over the cycle, and the engine operating points over the fuel map.

    Args:
        trace: a single-vehicle ``SimResult.trace`` (``soc``, ``eng_speed_rad_per_s``,
            ``eng_torque_nm``, ``fuel_rate_g_per_s``).
        vehicle: the :class:`~phev_marl.sim.Vehicle` (fuel map and torque curve).
        title: the figure title (cycle name, episode).

    Returns:
        A matplotlib ``Figure`` (Agg backend).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax_soc, ax_map) = plt.subplots(1, 2, figsize=(11, 4))
    soc = np.asarray(trace["soc"])
    ax_soc.plot(np.arange(1, soc.size + 1), soc, lw=1.0)
    ax_soc.set_xlabel("time [s]")
    ax_soc.set_ylabel("SoC [-]")
    ax_soc.set_title("battery SoC")
    ax_soc.grid(alpha=0.3)

    fmap = vehicle.engine.fuel_map
    tmax = vehicle.engine.max_torque
    x_rpm = np.asarray(fmap.x) * RPM_PER_RAD_PER_S
    z = np.asarray(fmap.z, dtype=float)
    if z.shape != (len(fmap.x), len(fmap.y)):
        z = z.T
    cs = ax_map.contourf(x_rpm, np.asarray(fmap.y), z.T, levels=15, cmap="viridis", alpha=0.8)
    fig.colorbar(cs, ax=ax_map, label="fuel rate [g/s]")
    ax_map.plot(np.asarray(tmax.x) * RPM_PER_RAD_PER_S, np.asarray(tmax.y), "k-", lw=1.5, label="max torque")
    w = np.asarray(trace["eng_speed_rad_per_s"])
    t = np.asarray(trace["eng_torque_nm"])
    on = np.asarray(trace["fuel_rate_g_per_s"]) > 0
    ax_map.scatter(w[on] * RPM_PER_RAD_PER_S, t[on], s=6, c="r", alpha=0.5, label=f"operating points ({on.sum()} s)")
    ax_map.set_xlabel("engine speed [rpm]")
    ax_map.set_ylabel("engine torque [N m]")
    ax_map.set_title("engine operating points")
    ax_map.legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def summary_table(results: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """A fixed-width table of ``{method: {cycle: {metric: value}}}``: fuel with the engine starts'
    fuel (``fuel_total_*`` when present, else the map's fuel), SoC-corrected, and the SoC.

    Example:
        >>> print(summary_table({"rule": {"udds": {"fuel_l_per_100km": 3.2, "fuel_corrected_l_per_100km": 3.4,
        ...                                        "soc_end": 0.27, "soc_error_pct": 1.7}}}))  # doctest: +NORMALIZE_WHITESPACE
        method                cycle      fuel [L/100km]  corrected [L/100km]  end SoC  SoC error [%]
        rule                  udds                3.200                3.400    0.270           1.70
    """
    head = f"{'method':<21} {'cycle':<10} {'fuel [L/100km]':>14}  {'corrected [L/100km]':>19}  {'end SoC':>7}  {'SoC error [%]':>13}"
    lines = [head]
    for method, per_cycle in results.items():
        for cycle, m in per_cycle.items():
            fuel = m.get(REPORTED_FUEL["fuel_l_per_100km"], m["fuel_l_per_100km"])
            corr = m.get(REPORTED_FUEL["fuel_corrected_l_per_100km"], m["fuel_corrected_l_per_100km"])
            lines.append(f"{method:<21} {cycle:<10} {fuel:>14.3f}  {corr:>19.3f}"
                         f"  {m['soc_end']:>7.3f}  {m['soc_error_pct']:>13.2f}")
    return "\n".join(lines)
