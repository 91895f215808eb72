# hydra/launcher=submitit_local: the submitit plugin's own option (its config class, registered as
# submitit_local_schema by phev_marl/train/config.py), with one change: the job files go into one
# folder per sweep, named by job id (<job id>_<task>_log.out ...), where the plugin's default
# ${hydra.sweep.dir}/.submitit/%j leaves an empty folder literally named %j.
defaults:
  - /submitit_local_schema@_here_
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit
