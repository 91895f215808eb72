"""Exported policies (files written by ``phev-marl export``) as ``simulate`` controllers that run without torch.

:class:`ExportedPolicy` is a :class:`~phev_marl.control.learned.LearnedController` (the env's
observation and driving rules) over an exported file in one of three formats:

* ``numpy`` (``.npz``, loadable with ``allow_pickle=False``): the actor weights and the observation
  layout; loads and acts with numpy alone (this module and what it imports need neither numba, nor
  gymnasium, pettingzoo, torch or scipy: docs/deployment.md, "The numpy-only guarantee"). Both agents' MLPs are fused into one MLP with
  block-diagonal weights, so a decision is one matrix product per layer, into preallocated float32
  buffers.
* ``onnx`` (``.onnx``, needs ``onnxruntime``) and ``torchscript`` (``.pt``, needs ``torch``): the same
  computation as a graph, observation ``(N, features)`` float32 -> action ``(N, 2)`` float32.

Every format maps an observation to the env's actions ``[u_mg1, u_mg2]`` in [-1, 1] (MG2's fixed
command already filled in for a ``single`` policy) and carries the same metadata (a JSON object:
system, the env options it was trained with, the observation's layout and scaling, action bounds, the
SoC target's calibration); docs/deployment.md describes it.

Every file also carries the SHA-256 of its content (:data:`SHA_KEY`: an ``.npz`` entry over every
other entry, a TorchScript extra file over every other record of the archive, an ONNX
``metadata_props`` entry over the rest of the serialized model), checked at load: a flipped byte is
refused with :class:`ExportFileError` naming the file, as is a file that cannot be read, carries
non-finite weights or damaged metadata. Files exported before the hash existed load without the
check, with a warning.

Example:
    >>> from phev_marl.control import ExportedPolicy
    >>> from phev_marl.sim import simulate
    >>> policy = ExportedPolicy.load("policy.npz")  # doctest: +SKIP
    >>> simulate(policy, "wltc", 0.28).summary["fuel_corrected_l_per_100km"]  # doctest: +SKIP
    4.2
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import warnings
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from phev_marl._io import RunFileError
from phev_marl.control.learned import SYSTEMS, LearnedController
from phev_marl.control.numpy_actor import ACTIVATIONS, NumpyActor
from phev_marl.envs.observation import ACCEL_REF_MPS2, OBSERVATION_FEATURES, SOC_OBS_SCALE, ObservationLayout
from phev_marl.envs.options import EnvArgumentError, EnvOptions

__all__ = ["ACTIVATIONS", "EXPORT_FORMATS", "EXPORT_FORMAT_VERSION", "EXPORT_SUFFIXES", "SHA_KEY", "SYSTEMS",
           "TORCHSCRIPT_SHA_FILE", "ExportFileError", "ExportedPolicy", "LearnedController", "NumpyActor",
           "arrays_sha256", "format_of",
           "onnx_with_sha", "torchscript_sha256"]

EXPORT_FORMATS: tuple[str, ...] = ("numpy", "onnx", "torchscript")
EXPORT_SUFFIXES: dict[str, str] = {"numpy": ".npz", "onnx": ".onnx", "torchscript": ".pt"}
"""The file suffix of each export format (how :meth:`ExportedPolicy.load` tells them apart)."""
EXPORT_FORMAT_VERSION = 3
"""Version of the exported files' layout and metadata (raised when either changes). Version 2 files
(the driving options as separate fields) are read too (:func:`file_options`)."""
READ_FORMAT_VERSIONS: tuple[int, ...] = (2, 3)
METADATA_KEY = "phev_marl"
"""Name of the metadata entry: an ``.npz`` array, an ONNX ``metadata_props`` key, a TorchScript extra file
(``phev_marl.json``)."""


SHA_KEY = "phev_marl_sha256"
"""The content hash's name: an ``.npz`` entry, an ONNX ``metadata_props`` key; TorchScript: the extra file
``phev_marl.sha256``."""
TORCHSCRIPT_SHA_FILE = "phev_marl.sha256"


class ExportFileError(RunFileError):
    """An exported file that cannot be used: unreadable or truncated, altered after it was written (its
    content hash), non-finite weights, missing or damaged metadata; the message names the file."""


def arrays_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    """The SHA-256 of an ``.npz`` export's entries (all but :data:`SHA_KEY`, by name: dtype, shape, bytes)."""
    h = hashlib.sha256()
    for name in sorted(k for k in arrays if k != SHA_KEY):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def torchscript_sha256(data: bytes) -> str:
    """The SHA-256 of a TorchScript archive's records, but its hash file and ``.data/serialization_id``
    (torch derives that id from the other records); names without the archive's top folder."""
    h = hashlib.sha256()
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        names = sorted(z.namelist(), key=lambda n: n.split("/", 1)[-1])
        for name in names:
            rel = name.split("/", 1)[-1]
            if rel in (f"extra/{TORCHSCRIPT_SHA_FILE}", ".data/serialization_id"):
                continue
            content = z.read(name)
            h.update(f"{rel}|{len(content)}|".encode())
            h.update(content)
    return h.hexdigest()


# An ONNX ModelProto's metadata_props entry (field 14) {key: SHA_KEY, value: 64 hex digits}, as protobuf
# serializes it: tag 0x72, length 84, then key (field 1) and value (field 2).
_ONNX_SHA_PREFIX = b"\x72\x54\x0a\x10" + SHA_KEY.encode() + b"\x12\x40"


def onnx_with_sha(data: bytes, with_entry: bytes) -> bytes:
    """Check that ``with_entry`` is ``data`` (a serialized ONNX model) plus one :data:`SHA_KEY` entry
    holding ``sha256(data)``; return it (RuntimeError if protobuf placed the bytes otherwise)."""
    stripped, sha = _onnx_split(with_entry)
    if stripped != data or sha != hashlib.sha256(data).hexdigest():
        raise RuntimeError("the ONNX model's content hash could not be placed in its metadata; export numpy or "
                           "torchscript instead.")
    return with_entry


def _onnx_split(data: bytes) -> tuple[bytes, str | None]:
    """A serialized ONNX model without its :data:`SHA_KEY` entry, and the hash it held (None: no entry)."""
    i = data.find(_ONNX_SHA_PREFIX)
    if i < 0:
        return data, None
    j = i + len(_ONNX_SHA_PREFIX)
    return data[:i] + data[j + 64:], data[j:j + 64].decode("ascii", "replace")


def _check_sha(path: Path, stored: str | None, actual: str) -> None:
    if stored is None:
        warnings.warn(f"exported policy {str(path)!r} carries no content hash (exported by a phev-marl before files "
                      "had one); it is loaded without the check.", stacklevel=4)
    elif stored != actual:
        raise ExportFileError(f"exported policy {str(path)!r} fails its content check (sha256 {actual[:16]}... differs "
                              f"from the {stored[:16]}... it was written with): the file was altered or damaged. "
                              "Export it again with `phev-marl export`.")


def format_of(path: str | Path) -> str:
    """The export format of a file name, by its suffix (:data:`EXPORT_SUFFIXES`); ValueError otherwise."""
    suffix = Path(path).suffix.lower()
    for fmt, suf in EXPORT_SUFFIXES.items():
        if suffix == suf:
            return fmt
    raise ValueError(f"cannot tell the export format of {str(path)!r} from its suffix {suffix!r}; expected one of "
                     f"{', '.join(f'{s} ({f})' for f, s in EXPORT_SUFFIXES.items())}.")


# -- the exported policy ---------------------------------------------------------------------------

_META_FIELDS = ("format_version", "system", "env_options", "observation_size", "t_ref_nm", "v_ref_mps",
                "soc_obs_scale", "accel_ref_mps2", "mg2_rule", "low", "high", "activation", "activation_param", "vehicle")
"""Fields every exported file's metadata has (docs/deployment.md)."""
_META_FIELDS_V2 = ("format_version", "system", "observation", "observation_size", "t_ref_nm", "v_ref_mps",
                   "soc_obs_scale", "accel_ref_mps2", "soc_ref", "mg2_rule", "mg1_start_threshold", "mg1_min_load",
                   "low", "high", "activation", "activation_param", "vehicle")
_V2_OPTIONS = ("observation", "soc_ref", "mg1_start_threshold", "mg1_min_load", "mg1_min_on_s", "braking_soc",
               "charge_ceiling")
"""The env options a version 2 file holds as top-level fields (the others did not act at drive time)."""


def file_options(meta: dict[str, Any], source: str) -> EnvOptions:
    """The env options of an exported file's metadata, read through :meth:`EnvOptions.from_dict`
    (a version 2 file's separate fields become the options dict; what it lacks takes the rule for older files)."""
    data = meta["env_options"] if meta["format_version"] >= 3 else {k: meta[k] for k in _V2_OPTIONS if k in meta}
    try:
        return EnvOptions.from_dict(data, source)
    except EnvArgumentError as exc:
        raise ValueError(f"{source}: the metadata's env option {exc.argument}: {exc}; re-export the policy with "
                         "`phev-marl export`.") from None


def check_metadata(meta: Any, source: str) -> dict[str, Any]:
    """The metadata of an exported file, validated (:class:`ExportFileError` naming the field and the file)."""
    try:
        return _check_metadata(meta, source)
    except ExportFileError:
        raise
    except ValueError as exc:
        raise ExportFileError(str(exc)) from None
    except (TypeError, KeyError, AttributeError) as exc:
        raise ExportFileError(f"{source}: the {METADATA_KEY!r} metadata is damaged ({type(exc).__name__}: {exc}); "
                              "re-export the policy with `phev-marl export`.") from None


def _check_metadata(meta: Any, source: str) -> dict[str, Any]:
    if not isinstance(meta, dict):
        raise ValueError(f"{source}: the {METADATA_KEY!r} metadata is not a JSON object; re-export the policy with "
                         "`phev-marl export`.")
    version = meta.get("format_version")
    if version not in READ_FORMAT_VERSIONS:
        raise ValueError(f"{source}: format_version {version!r}, this phev_marl reads versions "
                         f"{list(READ_FORMAT_VERSIONS)}; re-export the policy with this version.")
    missing = [k for k in (_META_FIELDS if version >= 3 else _META_FIELDS_V2) if k not in meta]
    if missing:
        raise ValueError(f"{source}: the metadata lacks {missing}; re-export the policy with `phev-marl export`.")
    if meta["system"] not in SYSTEMS:
        raise ValueError(f"{source}: system must be one of {list(SYSTEMS)}, got {meta['system']!r}.")
    names = file_options(meta, source).observation
    size = sum(OBSERVATION_FEATURES[n] for n in names)
    if meta["observation_size"] != size:
        raise ValueError(f"{source}: observation_size {meta['observation_size']!r} does not match the features "
                         f"{list(names)} ({size} entries); re-export the policy.")
    return meta


class ExportedPolicy(LearnedController):
    """An exported policy (``phev-marl export``) as a ``simulate`` controller; :meth:`load` reads a file.

    Args:
        meta: the file's metadata (:func:`check_metadata`).
        forward: observations ``(N, F)`` float32 -> env actions ``(N, 2)``.
        fmt: the format it came from (:data:`EXPORT_FORMATS`).
        path: the file.

    Example:
        >>> policy = ExportedPolicy.load("policy.npz")  # doctest: +SKIP
        >>> policy.act(np.zeros((1, policy.n_features), np.float32))  # doctest: +SKIP
        array([[-0.93,  0.41]])
    """

    name = "exported"

    def __init__(self, meta: dict[str, Any], forward: Callable[[np.ndarray], np.ndarray], fmt: str,
                 path: str | Path = "") -> None:
        source = str(path) or "metadata"
        meta = check_metadata(meta, source)
        super().__init__(meta["system"], file_options(meta, source), mg2_rule=meta["mg2_rule"],
                         soc_ref_shift=float(meta.get("soc_ref_shift", 0.0)))  # 0 in files exported before it
        self.meta = meta
        self.format = fmt
        self.path = Path(path)
        self._forward = forward
        self.n_features = int(meta["observation_size"])

    @classmethod
    def load(cls, path: str | Path, format: str | None = None) -> ExportedPolicy:
        """Read an exported policy; the format follows from the suffix (``.npz``, ``.onnx``, ``.pt``).

        ``numpy`` needs numpy only; ``onnx`` needs ``onnxruntime``; ``torchscript`` needs ``torch``.

        Raises:
            ValueError: the file does not exist, has an unknown suffix or lacks the metadata.
            ImportError: the runtime of its format is not installed (the message says what to install).
        """
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"exported policy {str(p)!r} does not exist; write one with "
                             "`phev-marl export run_dir=... format=numpy out=policy.npz`.")
        fmt = format if format is not None else format_of(p)
        if fmt not in EXPORT_FORMATS:
            raise ValueError(f"format must be one of {list(EXPORT_FORMATS)}, got {fmt!r}.")
        try:
            meta, forward = _LOADERS[fmt](p)
        except (ExportFileError, ImportError):
            raise
        except Exception as exc:  # noqa: BLE001 - the backend's own error on a damaged file (zip, protobuf, JSON ...)
            detail = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else "no detail"
            raise ExportFileError(f"exported policy {str(p)!r} is unreadable or damaged as a {fmt} file "
                                  f"({type(exc).__name__}: {detail}); export it again with `phev-marl export`.") from None
        return cls(meta, forward, fmt, p)

    def act(self, x: np.ndarray) -> np.ndarray:
        """Env actions ``(N, 2)`` as [u_mg1, u_mg2] in [-1, 1] for observations ``x`` (N, features) float32."""
        return self._forward(x)

    actions = act

    def check_layout(self, layout: ObservationLayout) -> None:
        """The vehicle must scale the observation as the one the policy was trained on."""
        ours = {"t_ref_nm": layout.t_ref_nm, "v_ref_mps": layout.v_ref_mps, "soc_obs_scale": SOC_OBS_SCALE,
                "accel_ref_mps2": ACCEL_REF_MPS2}
        for key, value in ours.items():
            if not math.isclose(float(self.meta[key]), float(value), rel_tol=1e-9):
                raise ValueError(
                    f"{self.path}: the policy was trained with {key}={self.meta[key]!r} (vehicle "
                    f"{self.meta['vehicle']!r}), this vehicle and phev_marl give {value!r}; drive it with the "
                    "vehicle it was trained on.")

    def __repr__(self) -> str:
        return f"ExportedPolicy(format={self.format!r}, system={self.system!r}, path={str(self.path)!r})"


def _json(text: str, path: Path) -> Any:
    try:
        return json.loads(text)
    except ValueError as exc:
        raise ExportFileError(f"{path}: the {METADATA_KEY!r} metadata is not valid JSON ({exc}); re-export the policy "
                              "with `phev-marl export`.") from None


def _check_finite(path: Path, named: Mapping[str, Any]) -> None:
    bad = [name for name, a in named.items() if not np.all(np.isfinite(np.asarray(a, dtype=np.float64)))]
    if bad:
        raise ExportFileError(f"exported policy {str(path)!r} holds non-finite (NaN or inf) weights in {bad[:3]}; its "
                              "actions would be NaN. Export a policy with finite weights.")


def _load_numpy(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    with np.load(path, allow_pickle=False) as f:
        if METADATA_KEY not in f:
            raise ExportFileError(f"{path}: no {METADATA_KEY!r} entry; it was not written by `phev-marl export`.")
        arrays = {name: f[name] for name in f.files}
    _check_sha(path, str(arrays[SHA_KEY]) if SHA_KEY in arrays else None, arrays_sha256(arrays))
    meta = check_metadata(_json(str(arrays[METADATA_KEY]), path), str(path))
    n_nets, n_layers = int(arrays["n_nets"]), int(arrays["n_layers"])
    weights = [[(arrays[f"net{i}_w{j}"], arrays[f"net{i}_b{j}"]) for j in range(n_layers)] for i in range(n_nets)]
    _check_finite(path, {f"net{i}_{k}{j}": a for i, layers in enumerate(weights) for j, wb in enumerate(layers)
                         for k, a in zip("wb", wb)})
    actor = NumpyActor(weights, meta["activation"], meta["activation_param"], meta["system"],
                       np.asarray(meta["low"]), np.asarray(meta["high"]), meta["mg2_rule"])
    if actor.n_features != meta["observation_size"]:
        raise ValueError(f"{path}: the first layer takes {actor.n_features} inputs, the metadata's observation "
                         f"has {meta['observation_size']}; re-export the policy.")
    return meta, actor


def _load_onnx(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise ImportError(f"running {path} needs onnxruntime: pip install 'phev-marl[export]'") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    data = path.read_bytes()
    stripped, stored = _onnx_split(data)
    _check_sha(path, stored, hashlib.sha256(stripped).hexdigest())
    sess = ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])
    props = sess.get_modelmeta().custom_metadata_map
    if METADATA_KEY not in props:
        raise ExportFileError(f"{path}: no {METADATA_KEY!r} metadata; it was not written by `phev-marl export`.")
    meta = check_metadata(_json(props[METADATA_KEY], path), str(path))
    name_in = sess.get_inputs()[0].name
    name_out = sess.get_outputs()[0].name

    def forward(x: np.ndarray) -> np.ndarray:
        return sess.run([name_out], {name_in: np.ascontiguousarray(x, dtype=np.float32)})[0].astype(np.float64)

    return meta, forward


def _load_torchscript(path: Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    try:
        import torch
    except ImportError as exc:
        raise ImportError(f"running {path} needs torch: pip install torch") from exc
    data = path.read_bytes()
    extra = {f"{METADATA_KEY}.json": "", TORCHSCRIPT_SHA_FILE: ""}
    module = torch.jit.load(io.BytesIO(data), map_location="cpu", _extra_files=extra)
    if not extra[f"{METADATA_KEY}.json"]:
        raise ExportFileError(f"{path}: no {METADATA_KEY}.json extra file; it was not written by `phev-marl export`.")
    stored = extra[TORCHSCRIPT_SHA_FILE]
    _check_sha(path, (stored.decode("ascii", "replace") if isinstance(stored, bytes) else stored) or None,
               torchscript_sha256(data))
    meta = check_metadata(_json(extra[f"{METADATA_KEY}.json"], path), str(path))
    _check_finite(path, {k: v.detach().float().numpy() for k, v in module.state_dict().items()
                         if v.is_floating_point()})
    module.eval()

    def forward(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).numpy().astype(np.float64)

    return meta, forward


_LOADERS: dict[str, Callable[[Path], tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]]] = {
    "numpy": _load_numpy, "onnx": _load_onnx, "torchscript": _load_torchscript}
