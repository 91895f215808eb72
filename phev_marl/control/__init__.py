"""Controllers for the multi-mode PHEV: one interface, rule-based, ECMS, adaptive ECMS and the DP optimum.

All of them run through :func:`phev_marl.sim.simulate`; ``phev_marl.control`` needs no torch. The
comparison with learned policies (Table 8) is one layer up, :mod:`phev_marl.evaluation`; an exported
policy, :class:`ExportedPolicy`, loads and acts with numpy alone (docs/deployment.md): the names here are
imported on first use (PEP 562), each with its own module only. :class:`FunctionPolicy` drives a policy
of any library.

Example:
    >>> from phev_marl.control import RuleBasedController
    >>> from phev_marl.sim import simulate
    >>> simulate(RuleBasedController(), "udds", 0.28).summary["shortfall_steps"]
    0
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

__all__ = [
    "AdaptiveECMSController", "BaseController", "CandidateEvaluator", "Controller", "DPConfig", "DPResult",
    "ECMSController", "ECMSTuning", "ExportedPolicy", "FunctionPolicy", "LearnedController", "OpenLoopController",
    "RuleBasedController", "RuleParams", "action_grid", "candidate_tables", "convergence_check", "from_actions",
    "dp_fuel_to_end_soc", "solve_dp", "tune_equivalence_factor",
]

# Each name's module, imported on first use (PEP 562): ``from phev_marl.control import ExportedPolicy``
# loads the exported policy and what it needs (numpy only), not the baselines (the simulator, numba).
_LAZY: dict[str, str] = {
    "BaseController": "phev_marl.control.controller",
    "CandidateEvaluator": "phev_marl.control.base", "Controller": "phev_marl.control.base",
    "OpenLoopController": "phev_marl.control.base", "action_grid": "phev_marl.control.base",
    "candidate_tables": "phev_marl.control.base", "from_actions": "phev_marl.control.base",
    "DPConfig": "phev_marl.control.dp", "DPResult": "phev_marl.control.dp", "convergence_check": "phev_marl.control.dp",
    "dp_fuel_to_end_soc": "phev_marl.control.dp", "solve_dp": "phev_marl.control.dp",
    "ExportedPolicy": "phev_marl.control.exported",
    "FunctionPolicy": "phev_marl.control.policy_function",
    "LearnedController": "phev_marl.control.learned",
    "AdaptiveECMSController": "phev_marl.control.ecms", "ECMSController": "phev_marl.control.ecms",
    "ECMSTuning": "phev_marl.control.ecms", "tune_equivalence_factor": "phev_marl.control.ecms",
    "RuleBasedController": "phev_marl.control.rule_based", "RuleParams": "phev_marl.control.rule_based",
}
"""Public name -> its module."""

if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from phev_marl.control.base import (CandidateEvaluator, Controller, OpenLoopController, action_grid,
                                        candidate_tables, from_actions)
    from phev_marl.control.controller import BaseController
    from phev_marl.control.dp import DPConfig, DPResult, convergence_check, dp_fuel_to_end_soc, solve_dp
    from phev_marl.control.ecms import AdaptiveECMSController, ECMSController, ECMSTuning, tune_equivalence_factor
    from phev_marl.control.exported import ExportedPolicy
    from phev_marl.control.learned import LearnedController
    from phev_marl.control.policy_function import FunctionPolicy
    from phev_marl.control.rule_based import RuleBasedController, RuleParams


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'phev_marl.control' has no attribute {name!r}")
    value = getattr(import_module(_LAZY[name]), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
