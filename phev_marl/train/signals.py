"""Stopping a training run cleanly on SIGINT (Ctrl-C) or SIGTERM.

The first signal only sets a flag (:attr:`StopSignal.signum`): the trainer finishes the current round of
updates, writes a checkpoint and ``metrics.json`` (``status: interrupted``) and raises
:class:`TrainingInterrupted`. A second signal stops at once (:class:`~phev_marl._signals.SignalStop`, a
``KeyboardInterrupt``); the files on disk are written atomically, so they stay whole. The handler is the
process's one (:mod:`phev_marl._signals`): the ``phev-marl`` command holds it from its first line, so
that a signal before or after training stops it with one line too; a library caller gets it for the
duration of ``Trainer.train``.

Example:
    >>> with StopSignal() as stop:
    ...     stop.signum is None
    True
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any

from phev_marl._signals import SignalStop, graceful

__all__ = ["SignalStop", "StopSignal", "TrainingInterrupted"]


class TrainingInterrupted(Exception):
    """SIGINT (Ctrl-C) or SIGTERM stopped training; a checkpoint and ``metrics.json`` (``status:
    interrupted``) were written. ``exit_code`` is 128 + the signal number (130, 143)."""

    def __init__(self, signum: int, run_dir: Path, episode: int) -> None:
        self.signum, self.run_dir, self.episode = signum, run_dir, episode
        self.exit_code = 128 + int(signum)
        name = signal.Signals(signum).name
        super().__init__(f"{name} after episode {episode}: checkpoint and metrics.json (status: interrupted) written "
                         f"in {run_dir}; continue with the same command plus trainer.resume=true "
                         f"hydra.run.dir={run_dir}")


class StopSignal:
    """While entered, the first SIGINT or SIGTERM sets :attr:`signum` instead of stopping the process; a
    second one raises :class:`~phev_marl._signals.SignalStop` (a ``KeyboardInterrupt``). The previous
    handlers come back on exit. Outside the main thread nothing is installed (signals stay with the
    caller)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._section: Any = None

    @property
    def name(self) -> str:
        """The received signal's name (``SIGINT``), or ``""``."""
        return "" if self.signum is None else signal.Signals(self.signum).name

    def _on_signal(self, signum: int) -> None:
        self.signum = signum
        # os.write, not print: the handler may run inside a write to sys.stderr (a reentrant print raises)
        os.write(sys.stderr.fileno(), f"\nphev-marl train: {signal.Signals(signum).name} received; stopping after "
                 "this round of updates (again to stop at once)\n".encode())

    def __enter__(self) -> StopSignal:
        self.signum = None
        section = graceful(self._on_signal)
        section.__enter__()
        self._section = section
        return self

    def __exit__(self, *exc: Any) -> Any:
        section, self._section = self._section, None
        return section.__exit__(*exc) if section is not None else None
