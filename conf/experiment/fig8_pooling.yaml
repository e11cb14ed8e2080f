# @package _global_
# Figure 8 of the paper: global average vs global max pooling of the last feature map, on
# MobileNet v1 with one dense layer per head and beta0 = 0.7, over 5 seeds with 6 evaluation
# episodes per iteration:
# `imitcli sweep +experiment=fig8_pooling`.
defaults:
  - override /backbone: mobilenet
  - override /head: linear

run_name: fig8_pooling
dagger:
  eval_episodes: 6  # >= 6 paired (seed, episode) units per seed: see `imitcli report --power`
  beta0: 0.7

hydra:
  sweeper:
    params:
      pooling: avg,max
      seed: 0,1,2,3,4
