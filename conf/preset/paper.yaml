# @package _global_
# The paper's literal setup (Hua et al. 2023, Table 2 and Groups 1.2 / 2.3 / 3.1): one vehicle, state
# [T_dem, SoC] (eq. 18), the unshaped reward of eq. 22-26, DDPG with batch 64, buffer 1e5, learning
# rates 1e-4 / 1e-3, 100 episodes. `phev-marl train preset=paper`; its results beside the default's
# are in docs/results.md.
defaults:
  - override /env: paper      # the paper's env: EnvOptions.preset("paper") (state eq. 18, rewards eq. 22-26, no ceiling)
env:
  backend: pettingzoo         # one vehicle through TorchRL's PettingZooWrapper
  num_envs: 1                 # the pettingzoo backend drives one vehicle
agent:
  algorithm: ddpg             # the paper's learner
  actor_lr: 1.0e-4            # Group 2.3
  critic_lr: 1.0e-3           # Group 2.3
  batch_size: 64              # Table 2
  buffer_size: 100000         # Table 2
  noise:
    annealing_frames: 40000   # frames of linear eps annealing
trainer:
  episodes: 100               # the paper's learning curves run 0-100 episodes (Fig. 7-8)
  frames_per_batch: 24        # env steps between two rounds of updates (24 divides the 1128-step cycle)
  updates_per_frame: 1.0      # one update per step (the paper's minibatch update per transition)
  updates_per_batch: null     # use updates_per_frame
  learning_starts: 1000       # frames collected before the first update
  eval_every: 5               # validate every 5 episodes
  validation_ref_shifts: [0.0]   # the paper's controller tracks the initial SoC (no calibrated target)
