"""``phev-marl export``: a trained policy as a file that runs outside phev-marl's training stack.

``phev-marl export run_dir=DIR format=numpy|onnx|torchscript [out=FILE] [policy=best|last]`` loads the
run's deterministic policy through :func:`phev_marl.train.policy.load_controller` (the same loader
``evaluate`` uses, so the checkpoint format is read in one place) and writes it:

* ``numpy`` (``.npz``): every actor layer's ``W (in, out)`` and ``b`` as float32 arrays plus the
  metadata, readable with ``np.load(..., allow_pickle=False)``; :class:`phev_marl.control.ExportedPolicy`
  runs it with numpy alone.
* ``torchscript`` (``.pt``): ``torch.jit.trace`` of :class:`DeployedActor`, the metadata as the extra
  file ``phev_marl.json``.
* ``onnx`` (``.onnx``): :class:`DeployedActor` through ``torch.onnx.export`` (the TorchScript-based
  exporter, opset 17, a dynamic batch dimension; the torch.export-based one, which needs
  ``onnxscript``, where the old one fails), the metadata as ``metadata_props["phev_marl"]``; needs the
  ``export`` extra (``onnx``, ``onnxruntime``).

Every format maps observations ``(N, features)`` float32 to env actions ``(N, 2)`` ``[u_mg1, u_mg2]``
(docs/deployment.md).

Example:
    >>> export_policy("outputs/train/2026-01-01_00-00-00", "numpy", "policy.npz")  # doctest: +SKIP
    PosixPath('policy.npz')
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn

import phev_marl
from phev_marl._cli_args import as_bool, default, help_text, keys, parse_overrides, wants_help
from phev_marl._io import atomic_write_bytes, check_output, os_error_line
from phev_marl.control.exported import (
    EXPORT_FORMAT_VERSION,
    EXPORT_FORMATS,
    EXPORT_SUFFIXES,
    METADATA_KEY,
    SHA_KEY,
    TORCHSCRIPT_SHA_FILE,
    arrays_sha256,
    check_metadata,
    onnx_with_sha,
    torchscript_sha256,
)
from phev_marl.envs.observation import ACCEL_REF_MPS2, SOC_OBS_SCALE, ObservationLayout
from phev_marl.sim.vehicle import load_vehicle
from phev_marl.train.policy import POLICIES, PolicyController, load_controller
from phev_marl.train.rundir import check_run_dir, run_files

__all__ = ["DeployedActor", "export_controller", "export_main", "export_policy", "metadata"]

ONNX_OPSET = 17
"""The ONNX opset of exported graphs (onnxruntime 1.16+ runs it)."""

class DeployedActor(nn.Module):
    """The deterministic policy as one module: observations ``(N, F)`` -> env actions ``(N, 2)``.

    ``multi``: each agent's MLP gives its action; ``single``: the MLP gives u_mg1 and u_mg2 is the
    env's fixed command; ``joint``: the MLP gives both. Each action is ``TanhDelta``'s deterministic
    value ``low + (high - low) * (tanh(z) + 1) / 2``, clipped to [-1, 1], as
    :class:`~phev_marl.train.policy.PolicyController` computes it.
    """

    def __init__(self, ctrl: PolicyController) -> None:
        super().__init__()
        import copy

        if ctrl.agent is not None:
            raise ValueError("export the whole learned system (agent=None); the agent= option is for evaluation.")
        self.nets = nn.ModuleList([copy.deepcopy(n).eval() for n in ctrl.actor_nets])
        self.system = ctrl.system
        cols = 1 if ctrl.system == "single" else 2
        self.register_buffer("low", ctrl._low.reshape(-1)[:cols].clone())
        self.register_buffer("high", ctrl._high.reshape(-1)[:cols].clone())
        self.register_buffer("mg2_rule", torch.tensor([ctrl._mg2_rule], dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.system == "multi":
            z = torch.cat([net(obs)[:, :1] for net in self.nets], dim=1)
        else:
            z = self.nets[0](obs)[:, :self.low.shape[0]]
        a = self.low + (self.high - self.low) * (torch.tanh(z) + 1.0) / 2.0
        if self.system == "single":
            a = torch.cat([a, self.mg2_rule.expand(a.shape[0], 1)], dim=1)
        return torch.clamp(a, -1.0, 1.0)


def metadata(ctrl: PolicyController, vehicle: Any, vehicle_name: str, activation: str, activation_param: float,
             source: dict[str, Any] | None = None) -> dict[str, Any]:
    """The metadata every exported file carries (:data:`phev_marl.control.exported._META_FIELDS`)."""
    layout = ObservationLayout(ctrl.observation, vehicle)
    cols = 1 if ctrl.system == "single" else 2
    meta = {
        "format_version": EXPORT_FORMAT_VERSION,
        "system": ctrl.system,
        "env_options": ctrl.options.to_dict(),  # the observation, target, driving rules and ceiling it drives with
        "observation_index": layout.index,
        "observation_size": layout.size,
        "t_ref_nm": layout.t_ref_nm,
        "v_ref_mps": layout.v_ref_mps,
        "soc_obs_scale": SOC_OBS_SCALE,
        "accel_ref_mps2": ACCEL_REF_MPS2,
        "mg2_rule": ctrl._mg2_rule,
        "soc_ref_shift": _one_shift(ctrl.soc_ref_shift),
        "low": ctrl._low.reshape(-1)[:cols].tolist(),
        "high": ctrl._high.reshape(-1)[:cols].tolist(),
        "activation": activation,
        "activation_param": activation_param,
        "vehicle": vehicle_name,
        "package_version": phev_marl.__version__,
        "input": "observation (N, observation_size) float32",
        "output": "action (N, 2) float32: [u_mg1, u_mg2] in [-1, 1], the env's actions",
    }
    if source:
        meta["source"] = source
    return check_metadata(meta, "export")


def _one_shift(shift: Any) -> float:
    if np.ndim(shift) != 0:
        raise ValueError("an exported policy tracks one target: soc_ref_shift must be one number, got one per vehicle.")
    return float(shift)


def export_controller(ctrl: PolicyController, fmt: str, out: str | Path, vehicle: Any, vehicle_name: str,
                      source: dict[str, Any] | None = None) -> Path:
    """Write ``ctrl`` (a :class:`PolicyController`) as an exported file of format ``fmt``; returns the path."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format must be one of {list(EXPORT_FORMATS)}, got {fmt!r}.")
    path = Path(out)
    if path.suffix.lower() != EXPORT_SUFFIXES[fmt]:
        raise ValueError(f"out={str(path)!r}: a {fmt} export is written to a {EXPORT_SUFFIXES[fmt]} file "
                         f"(ExportedPolicy.load tells the formats apart by suffix); e.g. out=policy{EXPORT_SUFFIXES[fmt]}.")
    if ctrl.agent_specific:
        raise ValueError(f"the policy observes {[n for n in ctrl.observation if n in ('agent_id', 'own_prev_action')]}: "
                         "its two agents see different observations, which the exported formats (one input for both "
                         "agents) do not carry yet; export a policy trained without agent_id / own_prev_action.")
    bad = [f"net{i}_{k}{j}" for i, layers in enumerate(ctrl.layers) for j, wb in enumerate(layers)
           for k, a in zip("wb", wb) if not np.all(np.isfinite(a))]
    if bad:
        raise ValueError(f"the policy's weights are not finite (NaN or inf in {bad[:3]}): its actions would be NaN; "
                         "nothing was exported. Export an earlier checkpoint or retrain.")
    meta = metadata(ctrl, vehicle, vehicle_name, ctrl.activation, ctrl.activation_param, source)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(meta)
    # Each format is built in memory with its content hash (phev_marl.control.exported.SHA_KEY), then
    # written through the one atomic writer: a failed export leaves no half file.
    if fmt == "numpy":
        arrays: dict[str, np.ndarray] = {METADATA_KEY: np.array(text), "n_nets": np.array(len(ctrl.layers)),
                                         "n_layers": np.array(len(ctrl.layers[0]))}
        for i, layers in enumerate(ctrl.layers):
            for j, (w, b) in enumerate(layers):
                arrays[f"net{i}_w{j}"] = w
                arrays[f"net{i}_b{j}"] = b
        arrays[SHA_KEY] = np.array(arrays_sha256(arrays))
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(path, buf.getvalue())
        return path
    module = DeployedActor(ctrl).eval()
    example = torch.zeros(1, meta["observation_size"])
    if fmt == "torchscript":
        with torch.no_grad():
            traced = torch.jit.trace(module, example, check_inputs=[(torch.zeros(3, meta["observation_size"]),)])
        first = io.BytesIO()
        torch.jit.save(traced, first, _extra_files={f"{METADATA_KEY}.json": text})
        sha = torchscript_sha256(first.getvalue())
        final = io.BytesIO()
        torch.jit.save(traced, final, _extra_files={f"{METADATA_KEY}.json": text, TORCHSCRIPT_SHA_FILE: sha})
        if torchscript_sha256(final.getvalue()) != sha:
            raise RuntimeError("torch.jit.save wrote different records twice; the content hash cannot be placed.")
        atomic_write_bytes(path, final.getvalue())
        return path
    try:
        import onnx
    except ImportError as exc:
        raise ImportError("format=onnx needs onnx: pip install 'phev-marl[export]'") from exc
    import warnings

    names = {"input_names": ["observation"], "output_names": ["action"], "opset_version": ONNX_OPSET}
    graph = path.with_name(path.name + ".graph.tmp")  # torch writes the graph to a path; the file is written below
    try:
        try:
            # The TorchScript-based exporter: 0.04 s for this graph and no onnxscript. torch 2.9+ announces
            # its removal; where it is gone, the torch.export-based exporter below takes over.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(module, (example,), str(graph), dynamic_axes={"observation": {0: "batch"},
                                  "action": {0: "batch"}}, dynamo=False, **names)
        except Exception as legacy_error:  # noqa: BLE001 - any failure of the deprecated path: try the new one
            try:
                import onnxscript  # noqa: F401
            except ImportError as exc:
                raise ImportError(f"torch's TorchScript-based ONNX exporter failed ({legacy_error}); its successor "
                                  "needs onnxscript: pip install onnxscript") from exc
            torch.onnx.export(module, (example,), str(graph), dynamo=True, verbose=False,
                              dynamic_shapes={"obs": {0: torch.export.Dim("batch")}}, **names)
        model = onnx.load(str(graph))
    finally:
        graph.unlink(missing_ok=True)
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, text
    onnx.checker.check_model(model)
    data = model.SerializeToString()
    entry = model.metadata_props.add()
    entry.key, entry.value = SHA_KEY, hashlib.sha256(data).hexdigest()
    atomic_write_bytes(path, onnx_with_sha(data, model.SerializeToString()))
    return path


def export_policy(run_dir: str | Path, fmt: str, out: str | Path | None = None, policy: str = "best",
                  progress: Callable[[str], None] | None = None) -> Path:
    """Export a ``phev-marl train`` run's deterministic policy (``best`` or ``last``); returns the file.

    ``out`` defaults to ``<run_dir>/export/policy_<policy><suffix>``. ``progress`` receives one line per
    stage (building the policy, writing the file); ``phev-marl export`` prints them to stderr.

    Raises:
        ValueError: naming the argument (format, policy, out's suffix) or the run dir.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format must be one of {list(EXPORT_FORMATS)}, got {fmt!r}.")
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {list(POLICIES)}, got {policy!r}.")
    say = progress if progress is not None else (lambda line: None)
    say(f"building the {policy} policy: the learner and its env from the run's config and checkpoint "
        "(the first run on a machine also compiles the simulator) ...")
    target = Path(out) if out is not None else Path(run_dir) / "export" / f"policy_{policy}{EXPORT_SUFFIXES[fmt]}"
    check_run_dir(run_dir, allow_unfinished=True)  # a run dir, before its export/ folder is made
    check_output(target, "out", protected=run_files(run_dir))  # before the work: never a run's own files
    ctrl = load_controller(run_dir, policy=policy)
    cfg = OmegaConf.load(Path(run_dir) / "config.yaml")
    name = str(cfg.vehicle.name)
    source = {"run_dir": str(Path(run_dir).resolve()), "policy": policy, "algorithm": str(cfg.agent.algorithm),
              "critic": str(cfg.agent.critic), "seed": int(cfg.seed)}
    say(f"writing {target} ({fmt}) ...")
    return export_controller(ctrl, fmt, target, load_vehicle(name), name, source)


def _stage(line: str) -> None:
    """One line per stage of ``phev-marl export`` on stderr (stdout keeps the result line)."""
    print(f"phev-marl export: {line}", file=sys.stderr, flush=True)


def export_main(argv: list[str]) -> int:
    """``phev-marl export run_dir=DIR format=numpy|onnx|torchscript [out=FILE] [policy=best|last]
    [allow_unfinished=false]``: a run that did not finish is refused unless ``allow_unfinished=true``
    (as ``evaluate``); the keys are ``phev_marl._cli_args.COMMAND_ARGS["export"]`` (``--help``).

    Returns:
        0 on success, 2 for a bad argument or run dir (the message names it), 3 when the format's
        package is missing.
    """
    if wants_help(argv):
        print(help_text("export", "write a trained policy as numpy (.npz), onnx or torchscript (docs/deployment.md)"))
        return 0
    example = "run_dir=outputs/<run> format=numpy out=policy.npz"
    try:
        args = parse_overrides(argv, keys("export"), example)
        if "run_dir" not in args:
            raise ValueError(f"run_dir is required: phev-marl export {example}")
        fmt = args.get("format", default("export", "format"))
        unfinished = args.get("allow_unfinished", default("export", "allow_unfinished"))
        _stage(f"loading the run {args['run_dir']} ...")
        check_run_dir(args["run_dir"], allow_unfinished=as_bool("allow_unfinished", unfinished))
        if "out" in args:
            check_output(args["out"], "out", protected=run_files(args["run_dir"]))
        path = export_policy(args["run_dir"], fmt, args.get("out"), args.get("policy", default("export", "policy")),
                             progress=_stage)
    except ValueError as exc:
        print(f"phev-marl export: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"phev-marl export: {exc}", file=sys.stderr)
        return 3
    except OSError as exc:
        print(f"phev-marl export: {os_error_line(exc)}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({fmt}); run it with phev_marl.control.ExportedPolicy.load({str(path)!r})")
    return 0
