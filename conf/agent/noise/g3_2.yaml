# Paper Group 3.2 (Table 4): OU decay rate ("beta", here theta) and variation (sigma).
# An overlay on agent.noise (typed by AgentConfig.noise); the other noise keys keep their values.
theta: 1.0e-4                # OU mean reversion, 1/s
sigma: 0.5                    # OU diffusion, 1/sqrt(s)
