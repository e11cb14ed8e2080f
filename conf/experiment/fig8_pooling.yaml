# @package _global_
# Figure 8 of the paper: global average vs global max pooling of the last feature map, on
# MobileNet v1 with one dense layer per head and beta0 = 0.7, over 3 seeds:
# `imitcli sweep +experiment=fig8_pooling`.
defaults:
  - override /backbone: mobilenet
  - override /head: linear

run_name: fig8_pooling
dagger:
  beta0: 0.7

hydra:
  sweeper:
    params:
      pooling: avg,max
      seed: 0,1,2
