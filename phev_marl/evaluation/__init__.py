"""The evaluation layer: baselines and learned policies side by side (the paper's Table 8 with DP).

It is the one layer that stands on both :mod:`phev_marl.control` (rule-based, ECMS, DP) and
:mod:`phev_marl.train` (learned policies from run directories); see docs/architecture.md. torch is
imported only when a learned method is asked for.

Example:
    >>> from phev_marl.evaluation import METHODS
    >>> METHODS
    ('rule', 'ecms', 'aecms', 'dp', 'single', 'joint', 'multi')
"""

from phev_marl.evaluation.compare import BASELINE_METHODS, COLUMNS, LEARNED_METHODS, METHODS, compare

__all__ = ["BASELINE_METHODS", "COLUMNS", "LEARNED_METHODS", "METHODS", "compare"]
