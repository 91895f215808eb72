"""Stable-Baselines3 on the two-agent PettingZoo env through SuperSuit: one shared SAC policy for mg1 and mg2.

    PYTHONPATH=. python examples/sb3_supersuit.py [--steps 20000] [--vehicles 2] [--cycle udds]
        [--score-cycles udds,wltc]

Trains the default env (``EnvOptions()``) with its observation extended by the agent features (below),
then prints the comparison table of the shared policy beside rule-based, adaptive ECMS and DP on
``--score-cycles`` (default UDDS) from SoC 0.28 (``phev_marl.evaluation.evaluate_policy`` with
``{"mg1": model, "mg2": model}``: each agent's own observation through the one model).

``phev_marl.envs.sb3.sb3_vec_env`` is SuperSuit's ``pettingzoo_env_to_vec_env_v1`` +
``concat_vec_envs_v1(..., base_class="stable_baselines3")`` with three fixes (truncation kept as
``TimeLimit.truncated`` so SAC bootstraps at cycle ends, the last step's info kept, ``seed=`` working).
The observation includes ``agent_id`` and ``own_prev_action`` so that the shared policy can tell the
agents apart (docs/env.md, "Parameter sharing").

Expected output (``--steps 300 --vehicles 1 --cycle`` a 100 s UDDS segment, the fast-tier test's
setting):

    SAC, one policy for both agents: 300 slot-steps, 2 slots x 150 steps; 2 cycle ends per slot
    replay buffer: 2 ends stored as timeouts, 0 as terminal
    last info of the cycle: fuel_g 0.0 g, SoC 0.2762 (the reset info is under info['reset_info'])

Then the comparison table (as ``phev-marl compare`` prints it): ``# Comparison (paper Table 8 with the
DP optimum)``, a section per ``--score-cycles`` cycle, a row each for Rule-based, Adaptive ECMS, DP
optimum and the trained policy, the same-SoC gap to DP among the columns.
"""

from __future__ import annotations

import argparse
from typing import Any, Sequence

import numpy as np

OBSERVATION = ["t_dem", "soc", "speed", "accel", "agent_id", "own_prev_action"]


def run(steps: int = 20000, vehicles: int = 2, cycle: Any = "learning", seed: int = 0,
        score_cycles: Sequence[Any] = ("udds",), **sac_kwargs: Any) -> dict:
    from stable_baselines3 import SAC

    from phev_marl.envs.options import make_options
    from phev_marl.envs.sb3 import sb3_vec_env
    from phev_marl.evaluation import evaluate_policy, markdown_table

    venv = sb3_vec_env(vehicles, cycle=cycle, observation=OBSERVATION)
    ends: list[dict] = []

    from stable_baselines3.common.callbacks import BaseCallback

    class LastInfos(BaseCallback):
        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    ends.append(dict(info))
            return True

    model = SAC("MlpPolicy", venv, seed=seed, verbose=0, **{"learning_starts": 100, **sac_kwargs})
    model.learn(total_timesteps=steps, callback=LastInfos())
    buf = model.replay_buffer
    n = buf.pos if not buf.full else buf.buffer_size
    dones, timeouts = buf.dones[:n], buf.timeouts[:n]
    # The comparison table: the shared model decides for each agent on that agent's observation.
    rows = evaluate_policy({"mg1": model, "mg2": model}, cycles=score_cycles, initial_socs=[0.28], system="multi",
                           options=make_options(observation=OBSERVATION), name="sb3_sac_shared")
    return {"rows": rows, "table": markdown_table(rows), "slots": venv.num_envs, "steps": steps, "slot_steps": n, "ends": ends,
            "ends_timeout": int((dones * timeouts).sum()), "ends_terminal": int((dones * (1 - timeouts)).sum())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--vehicles", type=int, default=2)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score-cycles", default="udds", help="comma-separated cycles of the comparison table")
    a = p.parse_args()
    r = run(a.steps, a.vehicles, a.cycle, a.seed, score_cycles=a.score_cycles.split(","))
    print(f"SAC, one policy for both agents: {r['steps']} slot-steps, {r['slots']} slots x {r['slot_steps']} steps; "
          f"{len(r['ends']) // r['slots']} cycle ends per slot")
    print(f"replay buffer: {r['ends_timeout']} ends stored as timeouts, {r['ends_terminal']} as terminal")
    if r["ends"]:
        last = r["ends"][-1]
        print(f"last info of the cycle: fuel_g {last['fuel_g']:.1f} g, SoC {last['soc']:.4f} "
              f"(the reset info is under info['reset_info'])")
        assert np.isfinite(last["fuel_g"])
    print(r["table"])


if __name__ == "__main__":
    main()
