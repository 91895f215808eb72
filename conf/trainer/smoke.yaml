# A few thousand frames: the tests' and the README's quick check (well under a minute).
defaults:
  - default
  - _self_

episodes: 3                   # training episodes (the batched backend's vehicles end theirs together)
max_episode_steps: 100        # truncate each episode after 100 s of the learning cycle
frames_per_batch: 640         # 10 steps of each of the 64 vehicles between two rounds of updates
updates_per_batch: 2          # gradient updates per collected batch
learning_starts: 1024         # frames before the first update (one minibatch)
eval_every: 0                 # validate only before and after training
progress: false               # no progress bar
compare_baselines: false      # skip the rule-based / DP table
