# @package _global_
# Figure 6's VGG19 at the paper's scale, over 6 seeds, not 24. Measured at its 96 px input on 2 CPU
# cores: a frame is 103 ms through VGG19 (batch 1, 1 thread), against 12 ms through MobileNet v1
# and 1.2 ms through the default NatureCNN, so a run's 22,500 frames (15 x 300 training, 15 x 6 x
# 200 evaluation) take about 40 minutes of CNN alone; and one training step of its pretraining (a
# batch of 64) takes 11.8 s, against 0.94 s for MobileNet v1. Six seeds give the paired verdicts'
# spread at a quarter of the cost; a GPU node (device=auto) is where more belong.
# `imitcli sweep +experiment=paper_fig6_vgg19`, beside `+experiment=paper_fig6`.
defaults:
  - override /backbone: vgg19
  - override /pooling: avg
  - override /head: linear

run_name: paper_fig6_vgg19
dagger:
  iterations: 15
  frames: 300
  eval_episodes: 6
  eval_frames: 200
  beta0: 0.7

hydra:
  sweeper:
    params:
      seed: range(0,6)
