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
  job:
    chdir: false              # paths on the command line stay relative to where you ran the command
  # The trainer writes .hydra/ (config, overrides) itself once the config is validated, so that a
  # rejected config leaves no run directory behind; the job log file is only created when written to.
  output_subdir: null
  job_logging:
    handlers:
      file:
        delay: true
