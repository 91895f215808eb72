# A whole experiment= study in a few minutes (tests, first tries): two rounds of 100 s episodes per job.
defaults:
  - default
  - _self_

episodes: 128                 # training episodes (two rounds of the 64 vehicles)
max_episode_steps: 100        # truncate each episode after 100 s of the learning cycle
frames_per_batch: 640         # 10 steps of each of the 64 vehicles between two rounds of updates
updates_per_batch: 4          # gradient updates per collected batch
learning_starts: 1024         # frames before the first update
eval_every: 0                 # validate only before and after training
progress: false               # no progress bar
compare_baselines: false      # skip the rule-based / DP table
convergence_window: 3         # CE moving-average window, episodes (leaves room for a stable run)
