# @package agent
# Paper Group 2.2: actor and critic learning rates (Table 3).
# An overlay on agent (typed by AgentConfig); the other agent keys keep their values.
actor_lr: 1.0e-3             # Adam learning rate of the actors, 1
critic_lr: 1.0e-3            # Adam learning rate of the critics, 1
