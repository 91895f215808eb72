"""Score any policy like ours: the comparison table of :func:`~phev_marl.evaluation.compare.compare` for
a policy of any library, beside rule-based, adaptive ECMS and the DP optimum.

:func:`evaluate_policy` wraps the policy in a :class:`~phev_marl.control.policy_function.FunctionPolicy`
(the env's observation builder and driving rules, so it drives exactly as the env does; the options'
``charge_ceiling`` supervises it as it does the trained policies), drives every case (cycles x initial
SoCs) at once where the cycles have equal lengths, and makes the rows with the comparison's one row
function (:func:`~phev_marl.evaluation.compare.table_rows`): the same-SoC gap to DP, SoC-corrected fuel
with the starts' fuel, SoC error, starts per km (docs/metrics.md). :func:`load_policy` reads what the
``policies.<name>=...`` key of ``phev-marl compare`` names: an exported file or ``module:callable``.

Example:
    >>> import numpy as np
    >>> from phev_marl.cycles import load
    >>> from phev_marl.evaluation import evaluate_policy, markdown_table
    >>> ev_only = lambda obs: np.tile([-1.0, 1.0], (obs.shape[0], 1))  # MG1 idle, MG2 full: all electric
    >>> rows = evaluate_policy(ev_only, cycles=[load("udds").segment(0, 100)], initial_socs=[0.3],
    ...                        baselines=("rule",), name="ev_only")
    >>> [r["method"] for r in rows]
    ['rule', 'ev_only']
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any, Sequence

from phev_marl.control.dp import DPConfig
from phev_marl.control.exported import EXPORT_SUFFIXES, ExportedPolicy
from phev_marl.control.learned import LearnedController
from phev_marl.control.policy_function import FunctionPolicy
from phev_marl.envs.gym_envs import MultiModePHEVSingleEnv
from phev_marl.envs.options import EnvOptions
from phev_marl.evaluation.compare import BASELINE_METHODS, compare
from phev_marl.sim.params import Vehicle

__all__ = ["DEFAULT_BASELINES", "evaluate_policy", "load_policy", "single_env_mg2_command"]

DEFAULT_BASELINES: tuple[str, ...] = ("rule", "aecms", "dp")
"""The rows beside the policy: rule-based, adaptive ECMS and the DP optimum (needed for the same-SoC gap)."""


def single_env_mg2_command() -> float:
    """MG2's fixed command in ``MultiModePHEV-Single-v0`` (read from the env, not restated here)."""
    return float(inspect.signature(MultiModePHEVSingleEnv).parameters["u_mg2_constant"].default)


def as_controller(policy: Any, system: str | None = None, options: EnvOptions | None = None,
                  name: str = "policy", on: str | None = None) -> LearnedController:
    """``policy`` as a learned controller: an exported file's path (``.npz``, ``.onnx``, ``.pt``), a
    :class:`~phev_marl.control.learned.LearnedController` (used as it is; ``system`` and ``options``
    must then be None), or anything :class:`~phev_marl.control.policy_function.FunctionPolicy` takes."""
    if isinstance(policy, (str, Path)):
        policy = ExportedPolicy.load(policy)
    if isinstance(policy, LearnedController):
        if system is not None and system != policy.system:
            raise ValueError(f"system={system!r}, but the policy {policy!r} is a {policy.system!r} policy; "
                             "leave system out (its own is used).")
        if options is not None and options != policy.options:
            raise ValueError(f"options are given, but the policy {policy!r} carries the env options it was trained "
                             "with; leave options out.")
        return policy
    system = "multi" if system is None else system
    mg2 = single_env_mg2_command() if system == "single" else None
    return FunctionPolicy(policy, system, options if options is not None else EnvOptions(), mg2_rule=mg2, on=on,
                          name=name)


def load_policy(spec: str, system: str | None = None) -> LearnedController:
    """The policy named by a ``policies.<name>=SPEC`` key: an exported file (``.npz``, ``.onnx``,
    ``.pt``: its system and options come from the file) or ``module:callable`` (importable from the
    current directory or ``PYTHONPATH``; ``system`` defaults to ``multi``, the options are the default env's).

    The callable is the policy itself, or a function of no arguments that returns it (e.g. one that
    loads an SB3 model): it is called once if it takes no argument.

    Raises:
        ValueError: the file or module does not exist, the attribute is missing, or ``system`` is given
            for an exported file.
    """
    spec = str(spec).strip()
    if Path(spec).suffix.lower() in EXPORT_SUFFIXES.values():
        if system is not None:
            raise ValueError(f"policies: {spec!r} is an exported file, which carries its system; drop its .system key.")
        return ExportedPolicy.load(spec)
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"policies: {spec!r} is neither an exported policy file ({', '.join(EXPORT_SUFFIXES.values())}) "
                         "nor module:callable (e.g. policies.mine=my_policies:ev_first).")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"policies: cannot import module {module_name!r} of {spec!r}: {exc}; put it on PYTHONPATH.") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policies: module {module_name!r} has no attribute {attr!r} ({spec!r}).")
        obj = getattr(obj, part)
    if callable(obj) and not hasattr(obj, "predict") and inspect.isfunction(obj):
        params = [p for p in inspect.signature(obj).parameters.values()
                  if p.default is inspect.Parameter.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        if not params:  # a factory: it returns the policy
            obj = obj()
    return as_controller(obj, system=system, name=attr)


def evaluate_policy(policy: Any, cycles: Sequence[Any] = ("udds", "wltc"), initial_socs: Sequence[float] = (0.28,),
                    system: str | None = None, options: EnvOptions | None = None,
                    baselines: Sequence[str] = DEFAULT_BASELINES, name: str = "policy", on: str | None = None,
                    vehicle: Vehicle | None = None, dp_config: DPConfig | None = None,
                    out_dir: str | Path | None = None, plots: bool = False, verbose: bool = False,
                    decide_per_row: bool = True) -> list[dict[str, Any]]:
    """The comparison table (``phev-marl compare``'s rows) of ``policy`` beside ``baselines``.

    Args:
        policy: what maps the env's observations to its actions: a function ``obs (N, F) float32 ->
            actions (N, 2)`` (``(N,)`` for ``single``), a Stable-Baselines3 model (``predict(obs,
            deterministic=True)``), a torch / TorchRL module, a dict ``{"mg1": ..., "mg2": ...}`` of them
            (:mod:`phev_marl.control.policy_function`), an exported file's path or an
            :class:`~phev_marl.control.ExportedPolicy` (or any learned controller).
        cycles: cycle names (``"learning"``: the learning cycle) or DriveCycles.
        initial_socs: initial SoCs.
        system: ``multi`` (default), ``joint`` or ``single``: which env's actions the policy gives
            (None for an exported policy: its own).
        options: the env options it was trained with (default ``EnvOptions()``, the env ``phev-marl
            train`` trains and the Gymnasium / PettingZoo envs build with no arguments); its
            ``charge_ceiling`` supervises the policy, as it does the trained ones.
        baselines: methods of :data:`~phev_marl.evaluation.compare.BASELINE_METHODS` beside it; ``dp``
            gives the same-SoC gap to DP that ranks the table (without it, rows rank on corrected fuel).
        name: the policy's method name in the rows.
        on: ``"torch"`` to call a plain function on tensors (see ``actions_function``).
        vehicle, dp_config: as :func:`~phev_marl.evaluation.compare.compare`.
        out_dir: also write compare.csv, compare.md, compare.json there (default: write nothing).
        plots: with ``out_dir``, the plots too.
        decide_per_row: True (default): each case decided on its own observation row, so every row
            equals a drive of its own (:func:`~phev_marl.evaluation.compare.drive_cases`); False: the
            policy called once per step on all cases of a batch (faster for a costly call).

    Returns:
        The rows (dicts of :data:`~phev_marl.evaluation.compare.COLUMNS`) per (cycle, initial SoC):
        the baselines, then the policy. :func:`~phev_marl.evaluation.compare.markdown_table` prints them.
    """
    for b in baselines:
        if str(b).strip().lower() not in BASELINE_METHODS:
            raise ValueError(f"baselines: unknown method {b!r}; expected some of {', '.join(BASELINE_METHODS)}.")
    ctrl = as_controller(policy, system=system, options=options, name=name, on=on)
    return compare(list(baselines), list(cycles), list(initial_socs), out_dir, dp_config=dp_config, vehicle=vehicle,
                   plots=plots, verbose=verbose, policies={name: ctrl}, decide_per_row=decide_per_row)
