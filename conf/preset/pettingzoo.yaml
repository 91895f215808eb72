# @package _global_
# The reference path: one vehicle through TorchRL's PettingZooWrapper (GymWrapper for single/joint),
# with the pre-batched default run's settings (50 episodes, 0.5 updates per frame, batch 64, state
# [t_dem, soc]; about 10 min on 2 cores). `phev-marl train preset=pettingzoo`. docs/training.md (Performance) compares its cost with the batched default.
env:
  backend: pettingzoo         # one vehicle through TorchRL's wrappers
  num_envs: 1                 # the pettingzoo backend drives one vehicle
  observation: [t_dem, soc]   # the paper's state (eq. 18), as the pre-batched default
agent:
  actor_lr: 1.0e-4            # Adam learning rate of the actors (paper Group 2.3)
  batch_size: 64              # minibatch, transitions
  buffer_size: 100000         # replay buffer capacity, transitions
  noise:
    annealing_frames: 40000   # frames of linear eps annealing
trainer:
  episodes: 50                # training episodes, one learning cycle (1128 s) each
  frames_per_batch: 24        # env steps between two rounds of updates (24 divides the 1128-step cycle)
  updates_per_frame: 0.5      # gradient updates per collected frame
  updates_per_batch: null     # use updates_per_frame
  learning_starts: 1000       # frames collected before the first update
  eval_every: 5               # validate every 5 episodes
