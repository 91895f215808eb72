# No TensorBoard output (metrics.json and checkpoints are still written).
defaults:
  - logger_schema
  - _self_

backend: none
log_dir: tb                   # unused without TensorBoard (the key of the schema)
figures: false
hparams: false
