# @package _global_
# Figure 7 of the paper: the head layout. 1024 (one dense layer), 1024-8, 1024-512, 1024-1024 on
# the default perception (NatureCNN; the paper: ImageNet MobileNet v1) + average pooling,
# beta0 = 0.75, over 5 seeds with 6 evaluation episodes per iteration:
# `imitcli sweep +experiment=fig7_heads`.
defaults:
  - override /pooling: avg

run_name: fig7_heads
dagger:
  eval_episodes: 6  # >= 6 paired (seed, episode) units per seed: see `imitcli report --power`
  beta0: 0.75

hydra:
  sweeper:
    params:
      head: linear,1024-8,1024-512,1024-1024
      seed: 0,1,2,3,4
