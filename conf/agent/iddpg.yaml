# Two DDPG agents (MG1, MG2) with independent critics (IDDPG), the paper's system. Schema: AgentConfig.
# Defaults: paper Table 2, critic depth of Group 1.2, learning rates of Group 2.3, OU noise of Group 3.1.
defaults:
  - /agent_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

system: multi                 # multi | single | joint
algorithm: ddpg               # ddpg (the paper) | td3 (twin critics, target smoothing, delayed actor)
critic: independent           # independent (IDDPG) | centralised (MADDPG)
actor_depth: 3                # hidden layers of each actor
actor_cells: 64               # units per hidden layer
critic_depth: 3               # hidden layers of each critic (paper Groups 1.1-1.6: 2..7)
critic_cells: 64              # units per hidden layer
activation: relu              # relu | tanh | elu | leaky_relu
actor_lr: 3.0e-4              # Adam learning rate of the actors, 1 (paper Group 2.3: 1e-4)
critic_lr: 1.0e-3             # Adam learning rate of the critics, 1
weight_decay: 1.0e-4          # L2 regularisation of both networks (Adam weight_decay), 1
lr_decay_frames: 0            # frames over which both learning rates fall linearly to lr_end_fraction; 0 = constant (the paper)
lr_end_fraction: 0.1          # the learning rates' fraction at the end of the decay, 1
preact_penalty: 0.0           # actor loss + w * mean(relu(|pre-tanh| - preact_bound)^2): keeps the actors out of tanh saturation (0 = off, the paper)
preact_bound: 3.0             # pre-tanh magnitude the penalty tolerates (tanh(3) = 0.995), 1
actor_warmup_updates: 0       # the first k gradient updates train the critics only, updates (0 = none, the paper)
policy_ema_tau: 0.0           # validate and keep an averaged actor: w_avg <- w_avg + tau (w - w_avg) after each actor step (0 = the online actor, the paper)
gamma: 0.99                   # discount factor per 1 s step
tau: 0.005                    # soft target update rate
batch_size: 1024              # minibatch, transitions (paper: 64)
buffer_size: 1000000          # replay buffer capacity, transitions (paper: 1e5)
noise:
  theta: 1.0e-4               # OU mean reversion ("beta" of Table 4), 1/s
  sigma: 0.2                  # OU diffusion, 1/sqrt(s)
  dt: 0.01                    # OU time step per env step, s (per-step std ~ sigma*sqrt(dt)); TorchRL default
  mu: 0.0                     # OU mean, 1
  eps_init: 1.0               # noise scale at the start of training, 1
  eps_end: 0.1                # noise scale after annealing_frames, 1
  annealing_frames: 500000    # frames of linear eps annealing
td3:                          # used with algorithm=td3 (Fujimoto et al. 2018)
  policy_noise: 0.2           # std of the target-action noise, action units
  noise_clip: 0.5             # the target noise is clipped to +-noise_clip
  policy_delay: 2             # actor and target updates every k critic updates
