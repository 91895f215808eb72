# @package _global_
# Paper Groups 3.1-3.3 (Table 4, theta = the paper's "beta" / sigma): 1e-4/0.2, 1e-4/0.5, 1e-3/0.2.
# Each group is one file of conf/agent/noise/. A multirun sweep:
#   phev-marl train experiment=ou_noise [seed=0,1,2] [hydra/launcher=joblib]
run_name: ou_noise

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +agent/noise: g3_1,g3_2,g3_3   # Groups 3.1 .. 3.3
      seed: "0"                      # seed axis: override with seed=0,1,2
