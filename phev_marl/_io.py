"""File writing shared by every layer: one atomic writer, one output-folder check.

A reader (a sweep report, ``phev-marl evaluate``, a resumed run) never sees a half-written file: the
data goes to ``<name>.tmp`` beside the target, is flushed to disk, and replaces the target in one
``os.replace`` (atomic on POSIX and Windows for a path on the same file system).

Example:
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> atomic_write_bytes(p, b"x"); write_text_if_changed(p, "x")
    False
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["atomic_write_bytes", "make_out_dir", "write_bytes_if_changed", "write_text_if_changed"]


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
    except BaseException:  # e.g. SIGINT mid-write: the target stays as it was, no temporary file stays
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
