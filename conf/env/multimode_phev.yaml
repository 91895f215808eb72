# multimode_phev_v0 (PettingZoo) and the Gymnasium ids MultiModePHEV-Single-v0 / -Joint-v0.
# Schema: EnvConfig in phev_marl/train/config.py.
defaults:
  - /env_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

cycle: learning               # training cycle: learning (4 phases reshuffled per episode), learning_fixed, a shipped name, or a CSV path
initial_soc: 0.28             # SoC at the start of each training episode, 1 (paper: 0.28)
initial_soc_range: null       # [low, high]: draw each episode's initial SoC uniformly (overrides initial_soc); null = fixed
relevance_ratio: 0.2          # R_rel of eq. 24, in [0, 1] (paper's best: 0.2)
alpha: 0.1                    # reward scale of power losses, 1/kW
beta_low: 300.0               # SoC-deficit weight of eq. 23 below soc_ref, 1 (calibration: docs/env.md)
equivalence_factor: 2.655     # price of cell energy in r_global, J of fuel per J: ECMS's factor tuned on learning_fixed (1 = the paper's eq. 25; docs/env.md, Rewards)
beta_high: 100.0              # SoC-surplus weight above soc_ref, 1 (paper's eq. 23: 0; experiments/engine_hysteresis_and_surplus/)
soc_ref: null                 # SoC target, 1; null = the episode's initial SoC
soc_ref_offset: 0.0           # each training episode's target is its initial SoC + U(-d, d), 1 (0 = the initial SoC itself)
charge_ceiling: 0.012          # no engine charging (MG1 idle, MG2 >= 0) while SoC + a stop's return >= target + this, released 0.003 below, 1; null = off (the paper; docs/env.md; experiments/charge_ceiling/)
charge_ceiling_in_training: false  # false: only validation and the learned controllers apply the ceiling (a supervisor over the policy); true: the training env too
observation: [t_dem, soc, speed, accel, engine_on]   # observed features (paper eq. 18: [t_dem, soc]); also prev_actions, progress, engine_on, agent_id, own_prev_action
reward_includes_motor_losses: true    # add MG1/MG2 and friction-brake losses to P_loss (false = the paper's Loss_eng + Loss_batt)
soc_shaping: 0.99             # discount of the potential-based SoC shaping, 1; 0 = off (paper)
mg1_start_threshold: 0.1      # MG1 load fraction that starts a stopped engine (hysteresis; 0.02 = none, the paper's; docs/env.md)
mg1_min_load: 0.35            # MG1's generating command is min_load + (1 - min_load) * g, 1 (0 = g itself, the paper's; 0.35: 37 kW, experiments/minimum_engine_power/)
mg1_min_on_s: 30              # least run time of a started engine, s: MG1 keeps generating until then (0 = none, the paper; rule-based and ECMS: 30)
braking_soc: false            # the SoC term and soc feature add the SoC an electric stop from the current speed returns (false = the SoC itself, the paper; docs/env.md)
mg1_start_cost: false         # mg1's local reward also pays the whole engine-start fuel (multi only)
mg2_soc_term: false           # mg2's local reward also has the SoC term (multi only; false = the paper: engine loss alone; experiments/minimum_engine_power/)
backend: batched              # batched: env.num_envs vehicles in one native TorchRL env | pettingzoo: one vehicle through PettingZooWrapper (reference)
num_envs: 64                  # vehicles of the batched backend (must be 1 for pettingzoo)
