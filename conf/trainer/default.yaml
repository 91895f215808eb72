# The default training run (`phev-marl train`): measured under 15 min on a 2-core CPU (docs/training.md).
# Schema: TrainerConfig in phev_marl/train/config.py.
defaults:
  - trainer_schema
  - _self_

episodes: 50                  # training episodes, one learning cycle (1128 s) each
max_episode_steps: null       # truncate episodes after this many steps; null = the whole cycle
frames_per_batch: 24          # env steps between two rounds of updates (24 divides the 1128-step cycle)
update_schedule: step         # step: updates after every batch | episode: the paper's outer loop
updates_per_frame: 0.5        # gradient updates per collected frame, 1 (when updates_per_batch is null)
updates_per_batch: null       # gradient updates per collected batch; null = frames x updates_per_frame
learning_starts: 1000         # frames collected before the first update
init_random_frames: 0         # frames of uniformly random actions at the start
eval_every: 5                 # evaluate the deterministic policy every k episodes (0: only before and after training)
eval_cycles: [udds, wltc]     # evaluation cycles (full cycles, through phev_marl.sim.simulate)
eval_initial_soc: null        # SoC at the start of each evaluation, 1; null = env.initial_soc
checkpoint_every: 1           # checkpoint every k episodes (and at the end)
save_replay_buffer: false     # also checkpoint the replay buffer so resume keeps it
resume: false                 # continue from the checkpoint in hydra.run.dir
num_threads: 1                # torch CPU threads (1 is fastest for these small networks)
progress: true                # tqdm progress bar
convergence_window: 5         # moving-average window of the convergence criterion, episodes
convergence_band: 0.05        # relative band around the final moving average, 1
compare_baselines: true       # print rule-based and DP results beside the learned ones at the end
