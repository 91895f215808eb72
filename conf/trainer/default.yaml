# The default training run (`phev-marl train`), on the batched backend: timing and results in docs/training.md.
# Schema: TrainerConfig in phev_marl/train/config.py.
defaults:
  - /trainer_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

episodes: 640                 # training episodes, one learning cycle (1128 s) each; 10 rounds of the 64 vehicles
max_episode_steps: null       # truncate episodes after this many steps; null = the whole cycle
frames_per_batch: 1536        # frames between two rounds of updates: 24 steps (divides the 1128-step cycle) x 64 vehicles
update_schedule: step         # step: updates after every batch | episode: the paper's outer loop
updates_per_frame: 0.5        # gradient updates per collected frame, 1 (when updates_per_batch is null)
updates_per_batch: 24         # gradient updates per collected batch; null = frames x updates_per_frame
learning_starts: 5000         # frames collected before the first update
init_random_frames: 0         # frames of uniformly random actions at the start
eval_every: 64                # validate the deterministic policy every k episodes, keep the best (0: only before and after training)
eval_every_frames: 0          # also validate every k collected frames, after that batch's updates (0: only at episode ends); the batched vehicles end their episodes together
validation_cycles: [learning_fixed, "learning[3,2,1,0]", "learning[1,3,0,2]", "learning[2,0,1,3]", "learning[3,1,0,2]", "learning[3,0,1,2]",
                    "learning[0,3,2,1]", "learning[0,2,3,1]", "learning[2,1,0,3]", "learning[1,0,3,2]", "learning[3,1,2,0]", "learning[0,3,1,2]"]
                              # policy selection: 12 of the 24 phase orders of the training cycle (the other 12 audit it), never the test cycles
validation_socs: [0.25, 0.28, 0.3]    # initial SoCs of the validation cases, 1
validation_ref_shifts: [0.0, -0.004, -0.008, -0.012]  # targets tried for each validated policy, off the initial SoC (negative: below); the best (selection key) is kept with the policy, 1
selection_soc_error_pct: 5.0  # a kept policy's worst validation SoC error counts as charge-sustaining up to this, % (eq. 28; the paper's 5 %)
eval_cycles: [udds, wltc]     # test cycles: before training and at the end (best and last policy)
eval_initial_soc: null        # SoC at the start of each evaluation, 1; null = env.initial_soc
checkpoint_every: 1           # checkpoint every k episodes (and at the end)
save_replay_buffer: false     # also checkpoint the replay buffer so resume keeps it
resume: false                 # continue from the checkpoint in hydra.run.dir
keep_finished: false          # a run dir that holds this config's finished run is kept, not trained again (a stopped sweep goes on with its other jobs)
num_threads: auto             # CPU threads (torch, numba, numpy BLAS): auto = 2, or 1 in a joblib/submitit_local job or on one core; an integer sets it
progress: true                # tqdm progress bar
convergence_window: 5         # moving-average window of the convergence criterion, episodes
convergence_band: 0.05        # relative band around the final moving average, 1
compare_baselines: true       # print rule-based and DP results beside the learned ones at the end
