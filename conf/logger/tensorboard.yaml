# TensorBoard through TorchRL's TensorboardLogger. Schema: LoggerConfig.
defaults:
  - /logger_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

backend: tensorboard          # tensorboard | none
log_dir: tb                   # sub-folder of the run dir holding the event files
figures: true                 # SoC trace and engine operating points at each evaluation
hparams: true                 # the flattened config as TensorBoard hparams
per_case_scalars: false       # also each validation case's metrics (val/<cycle>@<soc>/...); off: their means (val/mean/...)
