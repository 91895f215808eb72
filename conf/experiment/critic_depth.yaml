# @package _global_
# Paper Groups 1.1-1.6: critic depth 2..7, everything else at the defaults. A multirun sweep:
#   phev-marl train experiment=critic_depth [seed=0,1,2] [hydra/launcher=joblib]
run_name: critic_depth

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent.critic_depth: 2,3,4,5,6,7   # Groups 1.1 .. 1.6
      seed: "0"                          # seed axis: override with seed=0,1,2
