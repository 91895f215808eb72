# phev-marl training config (`phev-marl train [overrides]`). Schema: phev_marl/train/config.py (TrainConfig).
# One option per group; override a group with `agent=maddpg`, a key with `env.relevance_ratio=0.4`.
defaults:
  - train_schema
  - _self_
  - env: multimode_phev
  - vehicle: immd_phev
  - agent: iddpg
  - trainer: default
  - logger: tensorboard
  - preset: null              # a whole-run preset over several groups: pettingzoo (the reference path)
  - experiment: null          # a multirun sweep preset: critic_depth | learning_rate | ou_noise | relevance_ratio

seed: 0                       # seeds torch, numpy and the environment (a non-negative integer)
run_name: train               # experiment name: run and sweep folders, TensorBoard run name

hydra:
  run:
    dir: outputs/${run_name}/${now:%Y-%m-%d_%H-%M-%S}     # the run dir; set it to resume: hydra.run.dir=<old run>
  sweep:
    dir: multirun/${run_name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  help:                       # `phev-marl train --help`: the groups, then every key with its schema comment
    app_name: phev-marl train
    template: |
      phev-marl train: train DDPG agents (Hydra overrides: group=option, key=value; -m for a multirun sweep).

      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      $APP_CONFIG_GROUPS

      == Keys ==
      Override any key (key=value); each with its value in this config and its meaning (schema: phev_marl/train/config.py)

      ${phev_marl.key_help:}

      --cfg job prints the composed config; --hydra-help Hydra's own options.
      Shell completion (bash, zsh): eval "$$(phev-marl -sc install=bash)"
  job:
    chdir: false              # paths on the command line stay relative to where you ran the command
  # The trainer writes .hydra/ (config, overrides) itself once the config is validated, so that a
  # rejected config leaves no run directory behind; the job log file is only created when written to.
  output_subdir: null
  job_logging:
    handlers:
      file:
        delay: true
