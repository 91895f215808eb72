"""Tianshou SAC on a Gymnasium env with Tianshou's high-level API, defaults included (``watch=True``).

    PYTHONPATH=. python examples/tianshou_sac.py [--env joint|single] [--steps 20000] [--cycle udds]
        [--score-cycles udds,wltc]

Trains the default env (``EnvOptions()``, the env ``phev-marl train`` trains) through its Gymnasium id,
then prints the comparison table of the trained (deterministic) policy beside rule-based, adaptive ECMS
and DP on ``--score-cycles`` (default UDDS) from SoC 0.28 (``phev_marl.evaluation.evaluate_policy``
over a function that calls Tianshou's policy on a batch of observations).

``EnvFactoryRegistered`` makes the env by its id; Tianshou keeps terminated and truncated apart,
so SAC bootstraps at the end of the cycle without glue. After training, Tianshou "watches" the
policy with ``render_mode="human"`` (its default): on a machine without a display the env logs one
warning and the episodes run without a window.

Expected output (``--steps 300`` on a 100 s UDDS segment, the fast-tier test's setting):

    tianshou SAC on phev_marl/MultiModePHEV-Joint-v0: 300 steps, 1 epochs; watched 1 episodes, return -1520.2

Then the comparison table (as ``phev-marl compare`` prints it): ``# Comparison (paper Table 8 with the
DP optimum)``, a section per ``--score-cycles`` cycle, a row each for Rule-based, Adaptive ECMS, DP
optimum and the trained policy, the same-SoC gap to DP among the columns.
"""

from __future__ import annotations

import argparse
from typing import Any, Sequence

import phev_marl  # noqa: F401  (registers the Gymnasium ids)

IDS = {"joint": "phev_marl/MultiModePHEV-Joint-v0", "single": "phev_marl/MultiModePHEV-Single-v0"}


def run(env: str = "joint", steps: int = 20000, cycle: Any = "learning", seed: int = 0, hidden: int = 256,
        watch_episodes: int = 1, batch_size: int = 256, score_cycles: Sequence[Any] = ("udds",)) -> dict:
    import numpy as np
    import torch
    from tianshou.data import Batch
    from tianshou.highlevel.config import OffPolicyTrainingConfig
    from tianshou.highlevel.env import EnvFactoryRegistered, VectorEnvType
    from tianshou.highlevel.experiment import ExperimentConfig, SACExperimentBuilder

    from phev_marl.envs import EnvOptions
    from phev_marl.evaluation import evaluate_policy, markdown_table

    env_id = IDS[env]
    factory = EnvFactoryRegistered(task=env_id, venv_type=VectorEnvType.DUMMY, cycle=cycle)  # watch: "human"
    experiment = (
        SACExperimentBuilder(
            factory,
            ExperimentConfig(seed=seed, device="cpu", persistence_enabled=False, log_file_enabled=False,
                             watch_num_episodes=watch_episodes),
            OffPolicyTrainingConfig(max_epochs=1, epoch_num_steps=steps, num_training_envs=1, num_test_envs=1,
                                    buffer_size=max(steps, 1000), batch_size=batch_size, start_timesteps=100,
                                    collection_step_num_env_steps=1, test_step_num_episodes=1),
        )
        .with_actor_factory_default((hidden, hidden))
        .with_common_critic_factory_default((hidden, hidden))
        .build()
    )
    result = experiment.run()
    buffer = result.world.training_collector.buffer
    n = len(buffer)
    # The comparison table: Tianshou's policy on a batch of observations (deterministic outside training),
    # its actions mapped to the env's bounds as Tianshou's collector does.
    policy = result.world.algorithm.policy
    policy.eval()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = policy(Batch(obs=obs, info={})).act
        return policy.map_action(out.detach().cpu().numpy() if isinstance(out, torch.Tensor) else np.asarray(out))

    rows = evaluate_policy(act, cycles=score_cycles, initial_socs=[0.28], system=env, options=EnvOptions(),
                           name="tianshou_sac")
    return {"rows": rows, "table": markdown_table(rows), "env_id": env_id, "steps": steps, "epochs": 1, "buffer_rows": n,
            "truncated": int(buffer.truncated[:n].sum()), "terminated": int(buffer.terminated[:n].sum()),
            "watched": watch_episodes, "test_return": float(result.trainer_result.best_reward)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", choices=list(IDS), default="joint")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hidden", type=int, default=256, help="units of each hidden layer of the actor and critics")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--score-cycles", default="udds", help="comma-separated cycles of the comparison table")
    a = p.parse_args()
    r = run(a.env, a.steps, a.cycle, a.seed, hidden=a.hidden, batch_size=a.batch_size,
            score_cycles=a.score_cycles.split(","))
    print(f"tianshou SAC on {r['env_id']}: {r['steps']} steps, {r['epochs']} epochs; buffer: {r['truncated']} "
          f"truncated, {r['terminated']} terminated; watched {r['watched']} episodes; best test return "
          f"{r['test_return']:.1f}")
    print(r["table"])


if __name__ == "__main__":
    main()
