# @package _global_
# Paper Section 4.1 (Fig. 10): relevance ratio R_rel = 0, 0.2, 0.4, 0.6, 0.8 and 1. A multirun sweep:
#   phev-marl train experiment=relevance_ratio [seed=0,1,2] [hydra/launcher=joblib]
run_name: relevance_ratio

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env.relevance_ratio: 0.0,0.2,0.4,0.6,0.8,1.0
      seed: "0"                      # seed axis: override with seed=0,1,2
