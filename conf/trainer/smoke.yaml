# A few hundred frames: the tests' and the README's quick check (well under a minute).
defaults:
  - default
  - _self_

episodes: 3                   # training episodes
max_episode_steps: 100        # truncate each episode after 100 s of the learning cycle
frames_per_batch: 20          # env steps between two rounds of updates
learning_starts: 64           # frames before the first update (one minibatch)
updates_per_frame: 0.5        # gradient updates per collected frame
eval_every: 0                 # evaluate only before and after training
progress: false               # no progress bar
compare_baselines: false      # skip the rule-based / DP table
