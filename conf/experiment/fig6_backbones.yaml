# @package _global_
# Figure 6 of the paper: the perception backbone. MobileNet v1, VGG19 and InceptionV3 with one
# dense layer per head and beta0 = 0.7, over 5 seeds with 6 evaluation episodes per iteration:
# `imitcli sweep +experiment=fig6_backbones`.
defaults:
  - override /pooling: avg
  - override /head: linear

run_name: fig6_backbones
dagger:
  eval_episodes: 6  # >= 6 paired (seed, episode) units per seed: see `imitcli report --power`
  beta0: 0.7

hydra:
  sweeper:
    params:
      backbone: mobilenet,vgg19,inceptionv3
      seed: 0,1,2,3,4
