# @package _global_
# The paper's literal setup (Hua et al. 2023, Table 2 and Groups 1.2 / 2.3 / 3.1): one vehicle, state
# [T_dem, SoC] (eq. 18), the unshaped reward of eq. 22-26, DDPG with batch 64, buffer 1e5, learning
# rates 1e-4 / 1e-3, 100 episodes. `phev-marl train preset=paper`; its results beside the default's
# are in docs/results.md.
env:
  backend: pettingzoo         # one vehicle through TorchRL's PettingZooWrapper
  num_envs: 1                 # the pettingzoo backend drives one vehicle
  observation: [t_dem, soc]   # the paper's state (eq. 18)
  soc_shaping: 0.0            # the paper's literal reward (no potential-based shaping)
  beta_high: 0.0              # eq. 23: no SoC term above the target
  equivalence_factor: 1.0     # eq. 25: r_global = -P_loss
  reward_includes_motor_losses: false   # the paper's P_loss = Loss_eng + Loss_batt
  mg1_start_threshold: 0.02   # MG1's action as the plain load fraction: no hysteresis
  mg1_min_load: 0.0           # and no minimum load
  mg1_min_on_s: 0             # and no minimum engine run time
  mg2_soc_term: false         # eq. 26: mg2's local term is the engine loss alone
  charge_ceiling: null        # no charge ceiling
  charge_ceiling_in_training: true   # (irrelevant without a ceiling)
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
