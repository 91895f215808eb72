"""The base class of every controller: a name and two preallocated command buffers (numpy only).

It lives apart from :mod:`phev_marl.control.base` (candidate grids, open-loop replay, which need the
simulator) so that the learned controllers, an exported policy among them, import with numpy alone
(docs/deployment.md). ``phev_marl.control.base.BaseController`` is the same class.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # annotations only: the simulator (numba) is not needed to define a controller
    from phev_marl.sim.params import Vehicle
    from phev_marl.sim.simulate import ControllerInput

__all__ = ["BaseController"]


class BaseController(abc.ABC):
    """Base class: holds ``name`` and two preallocated command buffers ``_u1``, ``_u2`` of shape (N,).

    Subclasses override :meth:`__call__` (and :meth:`reset` to set up per-drive state, calling
    ``super().reset``). ``__call__`` must not allocate per step.

    Example:
        >>> import numpy as np
        >>> from phev_marl.control.base import BaseController
        >>> class AlwaysEV(BaseController):
        ...     name = "ev"
        ...     def __call__(self, obs):
        ...         self._u2.fill(1.0)
        ...         return self._u1, self._u2
        >>> from phev_marl.sim import simulate
        >>> simulate(AlwaysEV(), "udds", 0.5).summary["mode_share_ev"] > 0.99
        True
    """

    name: str = "controller"

    def __init__(self) -> None:
        self._u1 = np.zeros(0)
        self._u2 = np.zeros(0)
        self.n = 0

    def reset(self, n: int, cycle: Any, vehicle: Vehicle) -> None:
        """Allocate the command buffers for ``n`` vehicles (called by ``simulate`` before step 0)."""
        self.n = int(n)
        self._u1 = np.zeros(self.n)
        self._u2 = np.zeros(self.n)

    @abc.abstractmethod
    def __call__(self, obs: ControllerInput) -> tuple[np.ndarray, np.ndarray]:
        """The commands ``(u_mg1, u_mg2)`` for the step described by ``obs``, arrays of shape (N,)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
