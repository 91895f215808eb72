"""The evaluation layer: baselines and learned policies side by side (the paper's Table 8 with DP).

It is the one layer that stands on both :mod:`phev_marl.control` (rule-based, ECMS, DP) and
:mod:`phev_marl.train` (learned policies from run directories); see docs/architecture.md. torch is
imported only when a learned method is asked for. :func:`evaluate_policy` scores a policy of any
library the same way (docs/integrations.md).

Example:
    >>> from phev_marl.evaluation import METHODS
    >>> METHODS
    ('rule', 'ecms', 'aecms', 'dp', 'single', 'joint', 'multi')
"""

from phev_marl.evaluation.compare import BASELINE_METHODS, COLUMNS, LEARNED_METHODS, METHODS, compare, markdown_table
from phev_marl.evaluation.harness import evaluate_policy, load_policy

__all__ = ["BASELINE_METHODS", "COLUMNS", "LEARNED_METHODS", "METHODS", "compare", "evaluate_policy", "load_policy",
           "markdown_table"]
