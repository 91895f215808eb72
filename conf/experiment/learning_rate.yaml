# @package _global_
# Paper Groups 2.1-2.5 (actor lr / critic lr): 1e-4/1e-4, 1e-3/1e-3, 1e-4/1e-3, 1e-3/1e-4, 1e-5/1e-5.
# Each group is one file of conf/agent/lr/. A multirun sweep:
#   phev-marl train experiment=learning_rate [seed=0,1,2] [hydra/launcher=joblib]
run_name: learning_rate

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +agent/lr: g2_1,g2_2,g2_3,g2_4,g2_5   # Groups 2.1 .. 2.5
      seed: "0"                              # seed axis: override with seed=0,1,2
