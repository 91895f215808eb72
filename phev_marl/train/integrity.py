"""A checkpoint's content hash and its weight check: damage that would otherwise load without a word.

``torch.load`` does not check the bytes of a tensor: a flipped bit in a weight loads, evaluates,
exports and resumes. Every checkpoint therefore carries ``integrity`` = ``{"sha256", "package_version"}``,
the SHA-256 of its whole payload (every entry but ``integrity`` itself, whatever entries it holds:
tensors by dtype, shape and raw bytes, plain values by type and exact value, in the order they were
saved), written at save and checked at load (:func:`check_integrity`). A checkpoint written before the
hash existed has no ``integrity`` entry: it is read without the check, and a warning says so.

:func:`non_finite_tensors` finds NaN or infinite entries in the floating-point tensors of a payload:
a checkpoint whose weights are not finite is refused at load, and nothing is exported from it.

Example:
    >>> import torch
    >>> state = with_integrity({"w": torch.ones(2)})
    >>> check_integrity(state, "last.pt") is None
    True
"""

from __future__ import annotations

import hashlib
import struct
import warnings
from typing import Any

import torch

import phev_marl

__all__ = ["INTEGRITY_KEY", "check_integrity", "non_finite_tensors", "payload_sha256", "with_integrity"]

INTEGRITY_KEY = "integrity"
"""The checkpoint entry that holds the payload's hash and the package version that wrote it."""


def _feed(h: Any, obj: Any) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous().reshape(-1)
        h.update(b"T" + f"{t.dtype}{tuple(obj.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(b"{%d" % len(obj))
        for k, v in obj.items():
            _feed(h, k)
            _feed(h, v)
    elif isinstance(obj, (list, tuple)):
        h.update((b"[%d" if isinstance(obj, list) else b"(%d") % len(obj))
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, bool) or obj is None:
        h.update(b"b" + repr(obj).encode())
    elif isinstance(obj, int):
        h.update(b"i" + str(obj).encode() + b";")
    elif isinstance(obj, float):
        h.update(b"f" + struct.pack("<d", obj))
    elif isinstance(obj, str):
        data = obj.encode("utf-8", "surrogatepass")
        h.update(b"s%d:" % len(data) + data)
    elif isinstance(obj, bytes):
        h.update(b"y%d:" % len(obj) + obj)
    else:  # torch.dtype, torch.device ...: what weights_only loading can give besides the above
        h.update(b"?" + type(obj).__name__.encode() + b":" + repr(obj).encode())


def payload_sha256(state: dict[str, Any]) -> str:
    """The SHA-256 of a checkpoint's payload: every entry but :data:`INTEGRITY_KEY`, in order."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in state.items() if k != INTEGRITY_KEY})
    return h.hexdigest()


def with_integrity(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` with its :data:`INTEGRITY_KEY` entry (the payload's hash and this package's version)."""
    out = {k: v for k, v in state.items() if k != INTEGRITY_KEY}
    out[INTEGRITY_KEY] = {"sha256": payload_sha256(out), "package_version": phev_marl.__version__}
    return out


def check_integrity(state: dict[str, Any], source: str) -> None:
    """Check a loaded checkpoint against its hash; ValueError naming ``source`` on a mismatch.

    A payload without :data:`INTEGRITY_KEY` (written before checkpoints carried one) is accepted
    with a warning: its content cannot be checked.
    """
    entry = state.get(INTEGRITY_KEY)
    if entry is None:
        warnings.warn(f"checkpoint {source!r} carries no content hash (written by a phev-marl before checkpoints had "
                      "one); it is loaded without the check.", stacklevel=3)
        return
    if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str):
        raise ValueError(f"checkpoint {source!r}: its {INTEGRITY_KEY!r} entry is damaged; restore the file or retrain.")
    actual = payload_sha256(state)
    if actual != entry["sha256"]:
        raise ValueError(f"checkpoint {source!r} fails its content check (sha256 {actual[:16]}... differs from the "
                         f"{entry['sha256'][:16]}... written by phev-marl {entry.get('package_version', '?')}): the file "
                         "was altered or damaged after it was written. Restore it from a copy or retrain.")


def non_finite_tensors(obj: Any, prefix: str = "") -> list[str]:
    """The paths (``learner.loss.<name>``) of the floating-point tensors in ``obj`` holding NaN or inf."""
    if isinstance(obj, torch.Tensor):
        return [prefix] if obj.is_floating_point() and not bool(torch.isfinite(obj).all()) else []
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in non_finite_tensors(v, f"{prefix}.{k}" if prefix else str(k))]
    if isinstance(obj, (list, tuple)):
        return [p for i, v in enumerate(obj) for p in non_finite_tensors(v, f"{prefix}[{i}]")]
    return []
