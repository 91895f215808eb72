# One DDPG agent on MultiModePHEV-Joint-v0: a 2-D action [u_mg1, u_mg2], global reward + SoC term.
defaults:
  - iddpg
  - _self_

system: joint
