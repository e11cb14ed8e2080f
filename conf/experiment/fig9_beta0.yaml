# @package _global_
# Figure 9 of the paper: the decay of the expert's share, beta = beta0^(i-1), for beta0 = 0.5, 0.7,
# 0.95 on the default perception (NatureCNN) + average pooling + one dense layer per head, over 5 seeds
# with 6 evaluation episodes per iteration:
# `imitcli sweep +experiment=fig9_beta0`.
defaults:
  - override /pooling: avg
  - override /head: linear

run_name: fig9_beta0

dagger:
  eval_episodes: 6  # >= 6 paired (seed, episode) units per seed: see `imitcli report --power`

hydra:
  sweeper:
    params:
      dagger.beta0: 0.5,0.7,0.95
      seed: 0,1,2,3,4
