# About a minute: enough to see the learning curve move, not to converge.
defaults:
  - default
  - _self_

episodes: 64                  # one learning cycle of each of the 64 vehicles (~72k frames)
eval_every: 32                # validate every 32 episodes
compare_baselines: false      # skip the rule-based / DP table
