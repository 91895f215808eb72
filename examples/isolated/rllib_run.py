"""RLlib multi-agent PPO on multimode_phev_v0 (called by examples/isolated/rllib.sh, in its venv).

    python examples/isolated/rllib_run.py [--iterations 3] [--cycle learning]

RLlib's own ``ParallelPettingZooEnv`` wraps the env unchanged; each agent gets its own policy
(``policy_mapping_fn``: agent id -> policy id). RLlib keeps terminated and truncated apart.
"""

from __future__ import annotations

import argparse


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    from phev_marl.envs import multimode_phev_v0

    register_env("multimode_phev_v0", lambda cfg: ParallelPettingZooEnv(multimode_phev_v0.parallel_env(**cfg)))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    config = (
        PPOConfig()
        .environment("multimode_phev_v0", env_config={"cycle": a.cycle})
        .env_runners(num_env_runners=0, rollout_fragment_length=1128)
        .multi_agent(policies={"mg1", "mg2"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: agent_id)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"mg1": RLModuleSpec(), "mg2": RLModuleSpec()}))
        .training(train_batch_size_per_learner=2256, minibatch_size=256, num_epochs=4)
        .debugging(seed=a.seed)
    )
    algo = config.build_algo()
    result = {}
    for _ in range(a.iterations):
        result = algo.train()
    runners = result.get("env_runners", {})
    returns = runners.get("agent_episode_returns_mean", {})
    print(f"rllib ppo: {a.iterations} iterations, {runners.get('num_env_steps_sampled_lifetime', '?')} env steps, "
          f"{runners.get('num_episodes_lifetime', '?')} episodes; mean episode return "
          f"mg1 {returns.get('mg1', float('nan')):.1f} mg2 {returns.get('mg2', float('nan')):.1f}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
