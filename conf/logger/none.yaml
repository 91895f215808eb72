# No TensorBoard output (metrics.json and checkpoints are still written).
defaults:
  - logger_schema
  - _self_

backend: none
figures: false
hparams: false
