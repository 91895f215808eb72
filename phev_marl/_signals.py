"""SIGINT (Ctrl-C) and SIGTERM: the process stops with one line and exit code 128 + the signal number.

The ``phev-marl`` console script enters :func:`handle_signals` on its first line and leaves it when
the command ends, so that a signal at any moment (imports, building, the numba compile, training,
the final tables) stops the command with one line and exit code 130 (SIGINT) or 143 (SIGTERM),
never a traceback:

- by default a signal raises :class:`SignalStop` (a ``KeyboardInterrupt``) where the program is; the
  files on disk stay whole, as every write goes through :func:`phev_marl._io.atomic_write_bytes`;
- inside :func:`graceful` (the training loop) the first signal only calls the loop back, which
  finishes its round of updates, writes a checkpoint and stops itself; a second one raises
  :class:`SignalStop` at once;
- inside :func:`deferred` (a few system calls that must not be cut: taking and giving back a run
  dir's lock) a signal waits for the section's end.

Outside the main thread nothing is installed: signals stay with the caller.

Example:
    >>> with handle_signals():
    ...     with deferred():
    ...         pass
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["STOP_SIGNALS", "SignalStop", "children_ignore_sigint", "deferred", "graceful", "handle_signals",
           "stop_requested"]

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a command."""


class SignalStop(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the process at once. ``exit_code`` is 128 + the signal number;
    ``detail`` may say what the stopped part left on disk (set by it on the way out)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.detail = ""
        super().__init__(self.name)

    @property
    def name(self) -> str:
        """The signal's name (``SIGINT``)."""
        return signal.Signals(self.signum).name


class _State:
    def __init__(self) -> None:
        self.depth = 0                      # nesting of handle_signals
        self.old: dict[int, Any] = {}       # the handlers before the outermost handle_signals
        self.first: int | None = None       # the first signal received
        self.callbacks: list[Callable[[int], None]] = []  # graceful sections, innermost last
        self.deferring = 0                  # nesting of deferred sections
        self.pending: int | None = None     # a signal held by a deferred section


_STATE = _State()


def _handler(signum: int, frame: Any) -> None:  # noqa: ARG001
    st = _STATE
    if st.deferring:
        if st.pending is None:
            st.pending = signum
        return
    if st.first is None:
        st.first = signum
        if st.callbacks:  # a part that stops at its own pace
            st.callbacks[-1](signum)
            return
    raise SignalStop(st.first)


def stop_requested() -> int | None:
    """The first signal received inside :func:`handle_signals` (None if none came)."""
    return _STATE.first


@contextmanager
def handle_signals(ignore_after_stop: bool = False) -> Iterator[None]:
    """While entered, SIGINT and SIGTERM stop the process as the module docstring says. Nested entries
    share the outermost one's handler; on its exit the previous handlers come back, or, with
    ``ignore_after_stop`` once a signal came, both signals are ignored for the rest of the process
    (the process is ending: a late signal must not turn a clean stop into a traceback or a kill)."""
    st = _STATE
    if threading.current_thread() is not threading.main_thread():  # signals stay with the main thread
        yield
        return
    if st.depth == 0:
        st.first, st.pending = None, None
        for signum in STOP_SIGNALS:
            st.old[signum] = signal.signal(signum, _handler)
    st.depth += 1
    try:
        yield
    finally:
        st.depth -= 1
        if st.depth == 0:
            stopped = st.first is not None
            for signum, old in st.old.items():
                signal.signal(signum, signal.SIG_IGN if ignore_after_stop and stopped else old)
            st.old = {}
            st.first, st.pending = None, None


@contextmanager
def graceful(on_signal: Callable[[int], None]) -> Iterator[None]:
    """Inside, the first signal calls ``on_signal(signum)`` (which asks the running part to stop at its
    next check) instead of raising; a second raises :class:`SignalStop`. Installs the handler for the
    section where :func:`handle_signals` is not entered yet (a library caller).

    Raises:
        SignalStop: on entry, if a signal came before and the program went on.
    """
    if threading.current_thread() is not threading.main_thread():  # signals stay with the main thread
        yield
        return
    with handle_signals():
        if _STATE.first is not None:
            raise SignalStop(_STATE.first)
        _STATE.callbacks.append(on_signal)
        try:
            yield
        finally:
            _STATE.callbacks.remove(on_signal)


@contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Processes started inside ignore SIGINT for life (a spawned child keeps an ignored signal):
    Ctrl-C in a terminal reaches the whole process group, and the parent stops its children itself.
    A SIGINT to this process meanwhile is held and acts on the section's end."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield  # no signal masks (not POSIX): children keep the default
        return
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # held, not lost, while ignored
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


@contextmanager
def deferred() -> Iterator[None]:
    """A signal that arrives inside waits for the section's end (then acts as it would have). Only
    while :func:`handle_signals` is entered; keep the section short (a few system calls)."""
    st = _STATE
    if st.depth == 0:
        yield
        return
    st.deferring += 1
    try:
        yield
    finally:
        st.deferring -= 1
        if st.deferring == 0 and st.pending is not None:
            signum, st.pending = st.pending, None
            _handler(signum, None)
