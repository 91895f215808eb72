# Single-agent DDPG on MultiModePHEV-Single-v0 (the paper's baseline): one actor on MG1, MG2 by rule.
defaults:
  - iddpg
  - _self_

system: single
