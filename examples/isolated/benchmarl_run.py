"""One BenchMARL run on multimode_phev_v0 (called by examples/isolated/benchmarl.sh, in its venv).

    python examples/isolated/benchmarl_run.py --algo iddpg|maddpg [--frames 6000] [--cycle learning]

Off-policy IDDPG / MADDPG with separate actors per agent (``share_policy_params=False``, the paper's
setting), on CPU, no loggers, evaluation on the last iteration only; prints the frames, the episodes
and the mean return of the episodes that ended in the last collection (NaN if none did).
"""

from __future__ import annotations

import argparse
import tempfile


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=["iddpg", "maddpg"], default="iddpg")
    p.add_argument("--frames", type=int, default=6000)
    p.add_argument("--cycle", default="learning")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()

    from benchmarl.algorithms import IddpgConfig, MaddpgConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from phev_marl.envs.benchmarl import phev_task

    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.share_policy_params = False
    cfg.max_n_frames = a.frames
    cfg.off_policy_collected_frames_per_batch = 1000
    cfg.off_policy_n_envs_per_worker = 1
    cfg.off_policy_n_optimizer_steps = 100
    cfg.off_policy_train_batch_size = 128
    cfg.evaluation = True
    cfg.evaluation_interval = a.frames
    cfg.evaluation_episodes = 1
    cfg.render = False
    cfg.loggers = []
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.save_folder = tempfile.mkdtemp(prefix="benchmarl_")
    algo = {"iddpg": IddpgConfig, "maddpg": MaddpgConfig}[a.algo].get_from_yaml()
    exp = Experiment(task=phev_task(cycle=a.cycle), algorithm_config=algo, model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=a.seed, config=cfg)
    exp.run()
    print(f"benchmarl {a.algo}: {exp.total_frames} frames, {exp.n_iters_performed} iterations; "
          f"mean return of the episodes collected in the last iteration {exp.mean_return:.1f}")


if __name__ == "__main__":
    main()
