# A few minutes: enough to see the learning curve move, not to converge.
defaults:
  - default
  - _self_

episodes: 8                   # training episodes (~9k frames)
learning_starts: 500          # frames before the first update
eval_every: 4                 # evaluate every 4 episodes
compare_baselines: false      # skip the rule-based / DP table
