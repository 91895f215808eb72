# A whole experiment= study in a few minutes (tests, first tries): 12 short episodes per job.
defaults:
  - default
  - _self_

episodes: 12                  # training episodes
max_episode_steps: 100        # truncate each episode after 100 s of the learning cycle
frames_per_batch: 20          # env steps between two rounds of updates
learning_starts: 64           # frames before the first update
eval_every: 0                 # evaluate only before and after training
progress: false               # no progress bar
compare_baselines: false      # skip the rule-based / DP table
convergence_window: 3         # CE moving-average window, episodes (leaves room for a stable run)
