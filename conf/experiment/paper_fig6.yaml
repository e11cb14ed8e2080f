# @package _global_
# Figure 6 of the paper at the paper's scale, for the two backbones that allow it: MobileNet v1 and
# InceptionV3, with one dense layer per head, average pooling and beta0 = 0.7; 15 iterations of 300
# frames, 6 evaluation episodes of 200 frames after each, 24 seeds (48 runs; each backbone
# pretrains its own perception first). VGG19 has its own, smaller grid: `paper_fig6_vgg19`.
# `imitcli sweep +experiment=paper_fig6 --chunk 1/4` (and 2/4 ... 4/4, on any machines).
defaults:
  - override /pooling: avg
  - override /head: linear

run_name: paper_fig6
dagger:
  iterations: 15
  frames: 300
  eval_episodes: 6
  eval_frames: 200
  beta0: 0.7

hydra:
  sweeper:
    params:  # seed first: the grid is seed-major, so each --chunk holds whole seeds of every variant, paired
      seed: range(0,24)
      backbone: mobilenet,inceptionv3
