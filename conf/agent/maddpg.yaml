# MADDPG: the IDDPG agents with centralised critics (each critic sees both agents' observations and actions).
defaults:
  - iddpg
  - _self_

critic: centralised
