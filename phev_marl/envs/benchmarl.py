"""BenchMARL task for ``multimode_phev_v0`` (optional: importing this module imports BenchMARL; nothing else in
the package imports it).

BenchMARL pins its own TorchRL (1.5.2: torchrl 0.11), older than the one phev-marl trains with, so it
runs in a venv of its own: ``examples/isolated/benchmarl.sh`` builds one (CPU torch first) and runs
IDDPG and MADDPG with this task. In that venv::

    from benchmarl.algorithms import IddpgConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from phev_marl.envs.benchmarl import phev_task

    task = phev_task(cycle="learning")
    Experiment(task=task, algorithm_config=IddpgConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

The task wraps the env with TorchRL's ``PettingZooWrapper`` in one group ``agents`` (``mg1``, ``mg2``),
continuous actions, no separate state, ``render_mode="rgb_array"`` (BenchMARL's evaluation videos),
and the cycle's length as ``max_steps``. With one group BenchMARL shares one policy between the
agents unless ``ExperimentConfig.share_policy_params=False`` (the paper's independent actors); the
default observation therefore includes ``agent_id`` and ``own_prev_action`` (docs/env.md, "Parameter
sharing"), so that a shared policy can tell them apart.
"""

from __future__ import annotations

from typing import Any

__all__ = ["DEFAULT_CONFIG", "PHEVTask", "PHEVTaskClass", "phev_task"]

DEFAULT_CONFIG: dict[str, Any] = {
    "cycle": "learning",
    "observation": ["t_dem", "soc", "speed", "accel", "agent_id", "own_prev_action"],
}
"""The task's env arguments unless given (any argument of ``multimode_phev_v0.parallel_env``)."""


try:
    from benchmarl.environments.common import Task
    from benchmarl.environments.pettingzoo.common import PettingZooClass
except ImportError:
    raise ImportError("phev_marl.envs.benchmarl needs BenchMARL (pip install benchmarl, in a venv of its own: see "
                      "examples/isolated/benchmarl.sh).") from None
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType

from phev_marl.envs import multimode_phev_v0


class PHEVTaskClass(PettingZooClass):
    """``multimode_phev_v0`` as a BenchMARL task; the specs are those of BenchMARL's PettingZoo tasks.
    (Module-level classes: BenchMARL pickles the task into its run folder.)"""

    def _env_kwargs(self) -> dict[str, Any]:
        return {**DEFAULT_CONFIG, **self.config}

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any):
        if not continuous_actions:
            raise ValueError("multimode_phev_v0 has continuous actions only; use a continuous algorithm "
                             "(IDDPG, MADDPG, MASAC, IPPO, MAPPO ...).")
        kwargs = self._env_kwargs()
        return lambda: PettingZooWrapper(
            multimode_phev_v0.parallel_env(render_mode="rgb_array", **kwargs),
            group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, categorical_actions=False, use_mask=False,
            done_on_any=False, return_state=False, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return False

    def max_steps(self, env: Any) -> int:
        return int(multimode_phev_v0.parallel_env(**self._env_kwargs()).core.n_steps)

    @staticmethod
    def env_name() -> str:
        return "phev_marl"


class PHEVTask(Task):
    """The tasks of phev-marl (one: the two-agent energy management)."""

    MULTIMODE_PHEV = None

    @staticmethod
    def associated_class():
        return PHEVTaskClass


def phev_task(**env_kwargs: Any) -> Any:
    """The BenchMARL task (a ``TaskClass``) over ``multimode_phev_v0.parallel_env(**env_kwargs)``, with
    :data:`DEFAULT_CONFIG` for what is not given."""
    return PHEVTask.MULTIMODE_PHEV.get_task(config=dict(env_kwargs))
