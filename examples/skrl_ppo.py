"""skrl IPPO and MAPPO on the two-agent PettingZoo env (``skrl.envs.wrappers.torch.wrap_env(..., "pettingzoo")``).

    PYTHONPATH=. python examples/skrl_ppo.py [--algo ippo|mappo] [--steps 20000] [--cycle udds]
        [--score-cycles udds,wltc]

Trains the default env (``multimode_phev_v0.parallel_env()``: ``EnvOptions()``, the env ``phev-marl
train`` trains). Each agent has its own Gaussian policy and value net (IPPO: the value sees the agent's observation;
MAPPO: the value sees the env's global state, ``env.state()``, which is the observation both agents
share: the two differ only with agent features or a richer state). **``time_limit_bootstrap=True``**:
skrl's default (False) treats the end of the cycle, a truncation, as a terminal state, so PPO's
advantages would see a cliff at every cycle end. After training, one deterministic run of the
cycle prints its fuel and SoC from the env's info, then the comparison table of the two policies (their
mean actions) beside rule-based, adaptive ECMS and DP on ``--score-cycles`` (default UDDS) from SoC
0.28 (``phev_marl.evaluation.evaluate_policy`` with a dict of one function per agent).

Expected output (``--algo mappo --steps 300`` on a 100 s UDDS segment as ``--cycle`` and ``--score-cycles``,
the fast-tier test's setting):

    mappo: 300 steps, 3 cycle ends; last cycle: fuel 399.3 g, SoC 0.2800 -> 0.3630

Then the comparison table (as ``phev-marl compare`` prints it): ``# Comparison (paper Table 8 with the
DP optimum)``, a section per ``--score-cycles`` cycle, a row each for Rule-based, Adaptive ECMS, DP
optimum and the trained policy, the same-SoC gap to DP among the columns.
"""

from __future__ import annotations

import argparse
from typing import Any, Sequence

import numpy as np


def _models(env: Any, algo: str, hidden: int, device: Any) -> dict[str, dict[str, Any]]:
    import torch
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model

    class Policy(GaussianMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            GaussianMixin.__init__(self, clip_actions=True)
            self.net = torch.nn.Sequential(torch.nn.Linear(self.num_observations, hidden), torch.nn.Tanh(),
                                           torch.nn.Linear(hidden, self.num_actions), torch.nn.Tanh())
            self.log_std = torch.nn.Parameter(torch.full((self.num_actions,), -0.5))

        def compute(self, inputs, role):
            return self.net(inputs["observations"]), {"log_std": self.log_std}

    class Value(DeterministicMixin, Model):
        def __init__(self, space, device, key):
            Model.__init__(self, observation_space=space, state_space=space, action_space=None, device=device)
            DeterministicMixin.__init__(self)
            self.key = key
            self.net = torch.nn.Sequential(torch.nn.Linear(space.shape[0], hidden), torch.nn.Tanh(),
                                           torch.nn.Linear(hidden, 1))

        def compute(self, inputs, role):
            return self.net(inputs[self.key]), {}

    models = {}
    for uid in env.possible_agents:
        space = env.observation_spaces[uid] if algo == "ippo" else env.state_spaces[uid]
        models[uid] = {"policy": Policy(env.observation_spaces[uid], env.action_spaces[uid], device),
                       "value": Value(space, device, "observations" if algo == "ippo" else "states")}
    return models


def run(algo: str = "ippo", steps: int = 20000, cycle: Any = "learning", seed: int = 0, rollouts: int = 64,
        hidden: int = 64, score_cycles: Sequence[Any] = ("udds",)) -> dict:
    import torch
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.multi_agents.torch.ippo import IPPO, IPPO_CFG
    from skrl.multi_agents.torch.mappo import MAPPO, MAPPO_CFG
    from skrl.trainers.torch import SequentialTrainer
    from skrl.utils import set_seed

    from phev_marl.envs import multimode_phev_v0
    from phev_marl.evaluation import evaluate_policy, markdown_table

    set_seed(seed)
    raw = multimode_phev_v0.parallel_env(cycle=cycle)  # the default env
    env = wrap_env(raw, wrapper="pettingzoo")
    device = env.device
    models = _models(env, algo, hidden, device)
    memories = {uid: RandomMemory(memory_size=rollouts, num_envs=env.num_envs, device=device)
                for uid in env.possible_agents}
    common: dict[str, Any] = dict(rollouts=rollouts, learning_epochs=4, mini_batches=2, time_limit_bootstrap=True)
    common["experiment"] = {"write_interval": 0, "checkpoint_interval": 0}
    # skrl 2.1.1: IPPO_CFG / MAPPO_CFG.expand() rejects its own default ``{}`` for the *_kwargs fields
    # ("Specified keys (set()) do not match possible agents"); per-agent empty dicts pass.
    for key in ("learning_rate_scheduler_kwargs", "observation_preprocessor_kwargs", "state_preprocessor_kwargs",
                "value_preprocessor_kwargs"):
        common[key] = {uid: {} for uid in env.possible_agents}
    if algo == "ippo":
        agent = IPPO(possible_agents=env.possible_agents, models=models, memories=memories,
                     observation_spaces=env.observation_spaces, state_spaces=env.state_spaces,
                     action_spaces=env.action_spaces, device=device, cfg=IPPO_CFG(**common))
    else:
        agent = MAPPO(possible_agents=env.possible_agents, models=models, memories=memories,
                      observation_spaces=env.observation_spaces, state_spaces=env.state_spaces,
                      action_spaces=env.action_spaces, device=device, cfg=MAPPO_CFG(**common))
    ends = []
    original_step = raw.step

    def counting_step(actions):
        out = original_step(actions)
        if all(out[3].values()):
            ends.append(out[4]["mg1"])
        return out

    raw.step = counting_step
    before = [p.detach().clone() for p in models["mg1"]["policy"].parameters()]
    SequentialTrainer(env=env, agents=agent, cfg={"timesteps": steps, "headless": True, "disable_progressbar": True,
                                                   "close_environment_at_exit": False}).train()
    updated = any(not torch.equal(a, b) for a, b in zip(before, models["mg1"]["policy"].parameters()))
    raw.step = original_step
    # One deterministic cycle: the policies' mean actions.
    obs, info = raw.reset(seed=seed)
    policies = {uid: models[uid]["policy"] for uid in raw.possible_agents}
    while raw.agents:
        with torch.no_grad():
            act = {uid: policies[uid].act({"observations": torch.as_tensor(obs[uid]).reshape(1, -1)}, role="policy")[1][
                "mean_actions"].numpy().reshape(-1).clip(-1, 1).astype(np.float32) for uid in raw.agents}
        obs, _, _, _, info = raw.step(act)
    last = info["mg1"]

    # The comparison table: each agent's policy, its mean action on its own observation (batched).
    def mean_action(uid: str):
        def act(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                out = policies[uid].act({"observations": torch.as_tensor(obs)}, role="policy")[1]["mean_actions"]
            return out.numpy().reshape(-1).clip(-1, 1)
        return act

    rows = evaluate_policy({uid: mean_action(uid) for uid in raw.possible_agents}, cycles=score_cycles,
                           initial_socs=[0.28], system="multi", options=raw.options, name=f"skrl_{algo}")
    return {"rows": rows, "table": markdown_table(rows), "algo": algo, "steps": steps, "cycle_ends": len(ends), "fuel_g": last["fuel_g"],
            "soc_initial": last["soc_initial"], "soc_end": last["soc"], "updated": updated,
            "time_limit_bootstrap": agent.cfg.time_limit_bootstrap}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=["ippo", "mappo"], default="ippo")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score-cycles", default="udds", help="comma-separated cycles of the comparison table")
    a = p.parse_args()
    r = run(a.algo, a.steps, a.cycle, a.seed, score_cycles=a.score_cycles.split(","))
    print(f"{r['algo']}: {r['steps']} steps, {r['cycle_ends']} cycle ends; last cycle: fuel {r['fuel_g']:.1f} g, "
          f"SoC {r['soc_initial']:.4f} -> {r['soc_end']:.4f}")
    print(r["table"])


if __name__ == "__main__":
    main()
