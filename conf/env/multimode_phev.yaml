# The env of phev-marl train: multimode_phev_v0 (PettingZoo) and the Gymnasium ids MultiModePHEV-Single-v0 / -Joint-v0.
# Every key and its default come from phev_marl.envs.EnvOptions (the env's one list of options; their
# units and meanings: docs/env.md, "Options"), plus the trainer's backend and num_envs
# (phev_marl.train.config.TRAINER_ENV_KEYS). Override one with env.<key>=..., e.g. env.relevance_ratio=0.4;
# env=paper selects the paper's literal env (EnvOptions.preset("paper")).
defaults:
  - /env_schema@_here_   # the schema with the default env's values (phev_marl/train/config.py), outside the group: not an option
  - _self_
