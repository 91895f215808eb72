"""File writing shared by every layer: one atomic writer, one output check, one error for damaged files.

A reader (a sweep report, ``phev-marl evaluate``, a resumed run) never sees a half-written file: the
data goes to ``<name>.tmp`` beside the target, is flushed to disk, and replaces the target in one
``os.replace`` (atomic on POSIX and Windows for a path on the same file system).

Every sub-command checks its outputs with :func:`check_output` before it starts work (a folder where a
file is wanted, a path under a file, a folder it may not write in, a run directory's own files); a
reader of a file this package wrote (a run's ``config.yaml``, ``metrics.json``, checkpoints, exported
policies) raises :class:`RunFileError` (or a subclass) naming the file when it is damaged.

Example:
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> atomic_write_bytes(p, b"x"); write_text_if_changed(p, "x")
    False
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

__all__ = ["RunFileError", "atomic_write_bytes", "check_output", "make_out_dir", "os_error_line",
           "write_bytes_if_changed", "write_text_if_changed"]


class RunFileError(ValueError):
    """A file this package wrote (a run's config, metrics, checkpoint, replay buffer, an exported
    policy) is damaged, altered or not one of ours; the message names the file and how to go on. The
    CLI prints it as one line and exits 2. Subclasses: ``phev_marl.train.policy.CheckpointError``,
    ``phev_marl.control.exported.ExportFileError``."""


def atomic_write_bytes(path: str | Path, data: bytes, *, fsync: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (``path.tmp``, then ``os.replace``); the parent must exist.

    Args:
        path: the target file.
        data: its new content.
        fsync: flush the temporary file to disk before the replace (a crash then leaves the old or the
            new file, never an empty one).
    """
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:  # a full disk, a kill: no half-written .tmp left beside the target
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def write_bytes_if_changed(path: str | Path, data: bytes) -> bool:
    """Write ``data`` atomically unless ``path`` already holds exactly that; True when written.

    The parent folder is created. Leaving identical files untouched keeps a re-run of a report byte- and
    mtime-idempotent.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.is_file() and p.read_bytes() == data:
        return False
    atomic_write_bytes(p, data, fsync=False)
    return True


def write_text_if_changed(path: str | Path, text: str) -> bool:
    """:func:`write_bytes_if_changed` of ``text`` in UTF-8."""
    return write_bytes_if_changed(path, text.encode("utf-8"))


def _probe_writable(folder: Path, key: str, shown: Path) -> None:
    """Create and remove a temporary file in ``folder``: the one test that also holds for root on a
    read-only file system or a folder that refuses writes (``os.access`` does not)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".phev_marl_probe_", dir=folder)
    except OSError as exc:
        raise ValueError(f"{key}={str(shown)!r}: cannot write in {str(folder)!r} ({exc.strerror or exc}); pass a "
                         "writable location.") from None
    os.close(fd)
    os.unlink(name)


def check_output(path: str | Path, key: str = "out", *, folder: bool = False, create: bool = True,
                 protected: Iterable[str | Path] = ()) -> Path:
    """Check an output before any work (and create its folder); ValueError naming ``key`` otherwise.

    Refused: a folder where a file is wanted (``folder=False``) or a file where a folder is wanted, a
    path under an existing file, a location the process cannot write in (tested by writing a
    temporary file there: this holds for root and read-only file systems too), and a path that is or
    lies inside one of ``protected`` (a run directory's own files: :func:`phev_marl.train.rundir.run_files`).

    Args:
        path: the output file (or folder, with ``folder=True``).
        key: the argument that named it, for the messages (``out``, ``hydra.run.dir``).
        folder: the output is a folder rather than a file.
        create: create the output folder (or the file's folder) now; False checks the nearest
            existing folder instead and creates nothing.
        protected: files and folders no output may replace or write into.

    Returns:
        ``path`` as a Path.

    Example:
        >>> check_output("/etc/passwd/x.json")  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        ValueError: out='/etc/passwd/x.json' lies under '/etc/passwd', which is a file, not a folder; ...
    """
    out = Path(path)
    resolved = out.resolve()
    for p in protected:
        own = Path(p).resolve()
        if resolved == own or own in resolved.parents:
            raise ValueError(f"{key}={str(out)!r} would write over {str(p)!r}, one of a run directory's own files that "
                             "only `phev-marl train` writes; pass an output outside them (e.g. <run_dir>/export/ or "
                             "another folder).")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise ValueError(f"{key}={str(out)!r} lies under {str(parent)!r}, which is a file, not a folder; pass a "
                             "path in a folder.")
    if folder and out.exists() and not out.is_dir():
        raise ValueError(f"{key}={str(out)!r} is a file, not a folder; pass a folder for the output.")
    if not folder and out.is_dir():
        raise ValueError(f"{key}={str(out)!r} is an existing folder; pass a file name for the output.")
    target = out if folder else out.parent
    if create:
        make_out_dir(target, key if folder else f"{key} (its folder)")
    else:
        target = next(p for p in [target, *target.parents] if p.exists())
    _probe_writable(target, key, out)
    return out


def os_error_line(exc: OSError) -> str:
    """One line for an OS error met while reading or writing a file: what failed, on which path."""
    where = f" {exc.filename!r}" if exc.filename else ""
    where += f" -> {exc.filename2!r}" if getattr(exc, "filename2", None) else ""
    return (f"cannot read or write{where}: {exc.strerror or exc} (errno {exc.errno}); check the path, its "
            "permissions and the free disk space.")


def make_out_dir(path: str | Path, key: str = "out") -> Path:
    """Create an output folder now, before any work; ValueError naming ``key`` when it cannot be made
    (a file in the way, no permission), so a command fails before it computes anything."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{key}={str(out)!r} is a file, not a folder; pass a folder for the output.")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{key}={str(out)!r}: cannot create the output folder ({exc.strerror or exc}); pass a "
                         "writable folder.") from None
    return out
