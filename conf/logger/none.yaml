# No TensorBoard output (metrics.json and checkpoints are still written).
defaults:
  - /logger_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

backend: none
log_dir: tb                   # unused without TensorBoard (the key of the schema)
figures: false
hparams: false
per_case_scalars: false       # also each validation case's metrics (val/<cycle>@<soc>/...); off: their means (val/mean/...)
