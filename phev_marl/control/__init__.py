"""Controllers for the multi-mode PHEV: one interface, rule-based, ECMS, adaptive ECMS and the DP optimum.

All of them run through :func:`phev_marl.sim.simulate`; ``phev_marl.control`` needs no torch. The
comparison with learned policies (Table 8) is one layer up, :mod:`phev_marl.evaluation`; an exported
policy, :class:`ExportedPolicy`, runs with numpy alone (docs/deployment.md).

Example:
    >>> from phev_marl.control import RuleBasedController
    >>> from phev_marl.sim import simulate
    >>> simulate(RuleBasedController(), "udds", 0.28).summary["shortfall_steps"]
    0
"""

from phev_marl.control.base import (
    BaseController,
    CandidateEvaluator,
    Controller,
    OpenLoopController,
    action_grid,
    candidate_tables,
    from_actions,
)
from phev_marl.control.dp import DPConfig, DPResult, convergence_check, dp_fuel_to_end_soc, solve_dp
from phev_marl.control.exported import ExportedPolicy
from phev_marl.control.learned import LearnedController
from phev_marl.control.ecms import AdaptiveECMSController, ECMSController, ECMSTuning, tune_equivalence_factor
from phev_marl.control.rule_based import RuleBasedController, RuleParams

__all__ = [
    "AdaptiveECMSController", "BaseController", "CandidateEvaluator", "Controller", "DPConfig", "DPResult",
    "ECMSController", "ECMSTuning", "ExportedPolicy", "LearnedController", "OpenLoopController", "RuleBasedController", "RuleParams",
    "action_grid", "candidate_tables", "convergence_check", "from_actions",
    "dp_fuel_to_end_soc", "solve_dp", "tune_equivalence_factor",
]
