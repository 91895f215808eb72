"""Stopping a training run cleanly on SIGINT (Ctrl-C) or SIGTERM.

The first signal only sets a flag (:attr:`StopSignal.signum`): the trainer finishes the current round of
updates, writes a checkpoint and ``metrics.json`` (``status: interrupted``) and raises
:class:`TrainingInterrupted`. A second signal stops at once (``KeyboardInterrupt``); the files on disk
are written atomically, so they stay whole.

Example:
    >>> with StopSignal() as stop:
    ...     stop.signum is None
    True
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any

__all__ = ["StopSignal", "TrainingInterrupted"]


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
    """While entered, SIGINT and SIGTERM set :attr:`signum` (the first one) instead of stopping the
    process; a second one raises ``KeyboardInterrupt``. The previous handlers come back on exit. Outside
    the main thread nothing is installed (signals stay with the caller)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    @property
    def name(self) -> str:
        """The received signal's name (``SIGINT``), or ``""``."""
        return "" if self.signum is None else signal.Signals(self.signum).name

    def _handler(self, signum: int, frame: Any) -> None:  # noqa: ARG002
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        print(f"\nphev-marl train: {signal.Signals(signum).name} received; stopping after this round of updates "
              "(again to stop at once)", file=sys.stderr, flush=True)

    def __enter__(self) -> StopSignal:
        for signum in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[signum] = signal.signal(signum, self._handler)
            except ValueError:  # not the main thread: signals stay with the caller
                pass
        return self

    def __exit__(self, *exc: Any) -> None:
        for signum, handler in self._old.items():
            signal.signal(signum, handler)
        self._old = {}
