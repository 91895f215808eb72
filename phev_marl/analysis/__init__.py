"""Analysis of Hydra multirun sweeps: job tables, convergence, sensitivity (eq. 27), statistics, figures.

``phev-marl report sweep_dir=...`` (:func:`phev_marl.analysis.cli.report_main`) runs all of it. The
convergence episode (:mod:`phev_marl.train.convergence`) and the run-dir reader
(:mod:`phev_marl.train.rundir`) live one layer down, shared with the trainer.
The modules depend on numpy, PyYAML and Hydra's override parser; TensorBoard (reading event
files) and matplotlib (figures) are imported only when used, and torch never is.

* :mod:`~phev_marl.analysis.sweep`: read a multirun (one :class:`~phev_marl.analysis.sweep.JobResult`
  per job, failed and missing jobs included), write ``jobs.csv`` / ``jobs.md``.
* :mod:`~phev_marl.analysis.sensitivity`: PCA projection of a parameter group and ``L_s`` (Table 6).
* :mod:`~phev_marl.analysis.stats`: means with Student-t intervals and verdicts.
* :mod:`~phev_marl.analysis.figures`: the PNG analogues of Figs. 7-11.

Example:
    >>> from phev_marl.train.convergence import convergence_episode
    >>> convergence_episode([-9.0, -5.0, -5.0, -5.0, -5.0], window=2).episode
    3
"""

__all__ = ["cli", "figures", "sensitivity", "stats", "sweep"]
