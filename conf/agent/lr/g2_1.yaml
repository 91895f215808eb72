# @package agent
# Paper Group 2.1: actor and critic learning rates (Table 3).
# An overlay on agent (typed by AgentConfig); the other agent keys keep their values.
actor_lr: 1.0e-4             # Adam learning rate of the actors, 1
critic_lr: 1.0e-4            # Adam learning rate of the critics, 1
