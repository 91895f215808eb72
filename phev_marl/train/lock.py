"""One training process owns a run directory at a time: the lock file ``<run_dir>/.lock``.

:class:`~phev_marl.train.trainer.Trainer` takes the lock before it checks or writes anything in the
run directory (a fresh run and a resume alike) and gives it back when ``train()`` ends, however it
ends (done, an error, SIGINT/SIGTERM). The file is created atomically (``O_CREAT | O_EXCL``) and
holds its owner as JSON: ``pid``, ``host``, ``started`` (UTC) and, on Linux, the owner process's start
time, so that a reused pid is not mistaken for the owner. A lock whose owner no longer runs on this
host (a killed run) is stale: the next training takes it over with a warning naming the old owner.
A live lock refuses a second training with :class:`RunDirLocked`, naming the owner.

Readers (``evaluate``, ``compare``, ``report``) never look at the lock.

Example:
    >>> import tempfile
    >>> lock = RunLock(tempfile.mkdtemp())
    >>> lock.acquire(); lock.held
    True
    >>> lock.release(); lock.held
    False
"""

from __future__ import annotations

import json
import os
import socket
import time
import warnings
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: a stale lock is taken over without the guard
    fcntl = None  # type: ignore[assignment]

from phev_marl._signals import deferred

__all__ = ["LOCK_FILE", "RunDirLocked", "RunLock", "StaleLockWarning", "lock_alive", "read_owner"]

LOCK_FILE = ".lock"
"""The lock file of a run directory being trained."""

_HELD: dict[str, RunLock] = {}  # the run dirs this process holds, by resolved path


class RunDirLocked(ValueError):
    """The run directory is owned by another training (its pid, host and start time are in the message)."""


class StaleLockWarning(UserWarning):
    """A lock left by a training that no longer runs was taken over."""


def _proc_start(pid: int) -> str | None:
    """The start time of ``pid`` in clock ticks since boot (Linux ``/proc``), None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[19]  # field 22; the name in parentheses may hold spaces


def _alive(pid: int) -> bool:
    if os.name == "nt":  # os.kill would end the process there: assume it runs
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # runs, under another user
        return True
    except OSError:
        return False
    return True


def read_owner(run_dir: str | Path) -> dict[str, Any] | None:
    """The owner recorded in ``<run_dir>/.lock`` (``pid``, ``host``, ``started``), None without a lock."""
    try:
        text = (Path(run_dir) / LOCK_FILE).read_text()
    except (FileNotFoundError, NotADirectoryError):
        return None
    try:
        owner = json.loads(text)
    except ValueError:
        return {}
    return owner if isinstance(owner, dict) else {}


def lock_alive(owner: dict[str, Any]) -> bool:
    """Whether the owner a lock file records (:func:`read_owner`) may still be training: True on another
    host or without a pid (it cannot be checked from here), else whether its process runs (the same pid
    with the recorded start time, where ``/proc`` gives it)."""
    if owner.get("host") != socket.gethostname() or not isinstance(owner.get("pid"), int):
        return True
    pid = owner["pid"]
    if not _alive(pid):
        return False
    started, now = owner.get("proc_start"), _proc_start(pid)
    return started is None or now is None or started == now  # else the pid runs another process


def _describe(owner: dict[str, Any]) -> str:
    return (f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}, "
            f"started {owner.get('started', '?')}")


class RunLock:
    """The lock of one run directory, for this process.

    Args:
        run_dir: the run directory (created by :meth:`acquire` if missing).
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._key = str(self.run_dir.resolve())
        self._ino: int | None = None  # the lock file this object created, while it holds it
        self._pid = 0
        self._created: list[Path] = []  # folders acquire() made, removed again if empty on release

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._ino is not None

    def acquire(self) -> None:
        """Take the lock (taking over a stale one with a :class:`StaleLockWarning`).

        Raises:
            RunDirLocked: another training (live, or on another host) owns the run directory.
        """
        if self.held:
            return
        self._make_dirs()
        try:
            for _ in range(100):
                with deferred():  # a signal meanwhile acts once the lock is held, and is given back below
                    if self._create():
                        _HELD[self._key] = self
                        return
                owner = read_owner(self.run_dir)
                if owner is None:  # released meanwhile: try again
                    continue
                for _ in range(50):  # an empty file: its creator writes it this instant
                    if owner != {}:
                        break
                    time.sleep(0.02)
                    owner = read_owner(self.run_dir)
                if owner is None:
                    continue
                if self._is_stale(owner or {}):
                    self._take_over(owner or {})
                    continue
                raise self._locked(owner or {})
            raise RunDirLocked(f"run dir {self.run_dir} is contended: could not take its lock {self.path}")
        except BaseException:
            if self.held:  # a stop that came as it was taken (SIGINT, SIGTERM): given back at once
                self.release()
            self._remove_created()
            raise

    def release(self) -> None:
        """Give the lock back (delete the file if it is still this process's). Idempotent."""
        if self._ino is None:
            return
        with deferred():  # not cut by SIGINT/SIGTERM: the file goes with the training
            try:  # a forked child leaves its parent's lock alone
                if self._pid == os.getpid() and os.stat(self.path).st_ino == self._ino:
                    os.unlink(self.path)
            except OSError:
                pass
            self._ino = None
            if _HELD.get(self._key) is self:
                del _HELD[self._key]
        self._remove_created()

    # -- parts ------------------------------------------------------------------------------------

    def _make_dirs(self) -> None:
        missing = []
        p = self.run_dir
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first

    def _remove_created(self) -> None:
        """Folders made only to hold the lock go again when nothing else was written (a refused start)."""
        for d in self._created:
            try:
                d.rmdir()
            except OSError:
                break
        self._created = []

    def _create(self) -> bool:
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        owner = {"pid": os.getpid(), "host": socket.gethostname(),
                 "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "proc_start": _proc_start(os.getpid())}
        try:
            os.write(fd, json.dumps(owner).encode())
            self._ino, self._pid = os.fstat(fd).st_ino, os.getpid()
        finally:
            os.close(fd)
        return True

    def _is_stale(self, owner: dict[str, Any]) -> bool:
        if owner.get("pid") == os.getpid() and owner.get("host") == socket.gethostname():
            return self._key not in _HELD  # this process holds it, or a dead one with the same pid left it
        return not lock_alive(owner)

    def _take_over(self, owner: dict[str, Any]) -> None:
        """Delete the stale lock, under an exclusive ``flock`` of its file that every taker holds, and only
        if the path still is that file: of two processes that found it stale, one deletes it."""
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except FileNotFoundError:
            return
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.unlink(self.path)
                warnings.warn(f"run dir {self.run_dir}: taking over the stale lock of {_describe(owner)} "
                              "(that process no longer runs)", StaleLockWarning, stacklevel=4)
        finally:
            os.close(fd)

    def _locked(self, owner: dict[str, Any]) -> RunDirLocked:
        here = owner.get("host") == socket.gethostname()
        gone = ("" if here else f"; if no training runs on host {owner.get('host', '?')} any more, delete {self.path}")
        if not owner:
            return RunDirLocked(f"run dir {self.run_dir} is locked by an unreadable {self.path}; if no training "
                                "runs into it, delete that file, or pick another hydra.run.dir.")
        return RunDirLocked(f"run dir {self.run_dir} is in use by another training ({_describe(owner)}); wait for "
                            f"it to end or pick another hydra.run.dir{gone}.")
