"""Stable-Baselines3 SAC and TD3 on the Gymnasium envs, with SB3's own ``make_vec_env`` and no glue.

    PYTHONPATH=. python examples/sb3_gym.py [--algo sac|td3] [--env joint|single] [--steps 20000] [--cycle udds]
        [--score-cycles udds,wltc]

Trains the default env (``EnvOptions()``, the env ``phev-marl train`` trains) for ``--steps`` env steps
on ``--cycle`` (default the reshuffled learning cycle), drives UDDS once with the deterministic policy
and prints its fuel and SoC, then prints the comparison table of the trained policy beside rule-based,
adaptive ECMS and DP on ``--score-cycles`` (default UDDS) from SoC 0.28
(``phev_marl.evaluation.evaluate_policy``: same-SoC gap to DP, SoC-corrected fuel with starts, SoC
error, starts per km; docs/integrations.md). SB3's ``DummyVecEnv`` marks each
end of the cycle as a truncation (``info["TimeLimit.truncated"]``), so the replay buffer bootstraps
there. ``make_vec_env`` builds the env with ``render_mode="rgb_array"`` (SB3's default), which costs
nothing until ``render()`` is called.

Expected output (``--algo sac --steps 300 --cycle udds``, the fast-tier test's setting; 2-core CPU):

    sac on phev_marl/MultiModePHEV-Joint-v0: 300 steps, 1 episodes ended (1 truncated, 0 terminated)
    udds with the trained policy: fuel 0.0 g, SoC 0.2800 -> 0.2611

Then the comparison table (as ``phev-marl compare`` prints it): ``# Comparison (paper Table 8 with the
DP optimum)``, a section per ``--score-cycles`` cycle, a row each for Rule-based, Adaptive ECMS, DP
optimum and the trained policy, the same-SoC gap to DP among the columns.

(300 steps are a smoke run: the policy has not learnt to charge; tens of thousands of steps are a
start, see docs/integrations.md.)
"""

from __future__ import annotations

import argparse
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

import phev_marl  # noqa: F401  (registers the Gymnasium ids)

IDS = {"joint": "phev_marl/MultiModePHEV-Joint-v0", "single": "phev_marl/MultiModePHEV-Single-v0"}


def run(algo: str = "sac", env: str = "joint", steps: int = 20000, cycle: Any = "learning", seed: int = 0,
        eval_cycle: Any = "udds", score_cycles: Sequence[Any] = ("udds",), **algo_kwargs: Any) -> dict:
    """Train ``algo`` for ``steps`` steps on ``cycle``, drive ``eval_cycle`` once and score the policy on
    ``score_cycles`` (the rows, ``"table"``: the printed table); ``algo_kwargs`` go to the SB3 algorithm
    (the test passes small nets and batches)."""
    from phev_marl.evaluation import evaluate_policy, markdown_table

    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.env_util import make_vec_env

    env_id = IDS[env]
    venv = make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs={"cycle": cycle})
    cls = {"sac": SAC, "td3": TD3}[algo]
    model = cls("MlpPolicy", venv, seed=seed, verbose=0, **{"learning_starts": 100, **algo_kwargs})
    model.learn(total_timesteps=steps)
    buf = model.replay_buffer
    n = buf.pos if not buf.full else buf.buffer_size
    ended = int(buf.dones[:n].sum())
    truncated = int((buf.dones[:n] * buf.timeouts[:n]).sum())
    # Evaluation: one UDDS with the deterministic policy.
    test = gym.make(env_id, cycle=eval_cycle)
    obs, info = test.reset(seed=seed)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated_, info = test.step(action)
        done = terminated or truncated_
    # The comparison table: the model's predict(obs, deterministic=True), driven as the env drives it.
    rows = evaluate_policy(model, cycles=score_cycles, initial_socs=[0.28], system=env,
                           options=test.unwrapped.options, name=f"sb3_{algo}")
    return {"rows": rows, "table": markdown_table(rows),"algo": algo, "env_id": env_id, "steps": steps, "ended": ended, "truncated": truncated,
            "fuel_g": float(info["fuel_g"]), "soc_initial": float(info["soc_initial"]), "soc_end": float(info["soc"]),
            "replay_rows": n}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=["sac", "td3"], default="sac")
    p.add_argument("--env", choices=list(IDS), default="joint")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score-cycles", default="udds", help="comma-separated cycles of the comparison table")
    a = p.parse_args()
    r = run(a.algo, a.env, a.steps, a.cycle, a.seed, score_cycles=a.score_cycles.split(","))
    print(f"{r['algo']} on {r['env_id']}: {r['steps']} steps, {r['ended']} episodes ended "
          f"({r['truncated']} truncated, {r['ended'] - r['truncated']} terminated)")
    print(f"udds with the trained policy: fuel {r['fuel_g']:.1f} g, SoC {r['soc_initial']:.4f} -> {r['soc_end']:.4f}")
    assert np.isfinite(r["fuel_g"])
    print(r["table"])


if __name__ == "__main__":
    main()
