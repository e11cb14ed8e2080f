# @package _global_
# Figure 8 of the paper at the paper's scale: global average vs global max pooling on MobileNet v1
# with one dense layer per head, beta0 = 0.7; 15 iterations of 300 frames, 6 evaluation episodes of
# 200 frames after each, 24 seeds (48 runs; each pooling pretrains its own perception first):
# `imitcli sweep +experiment=paper_fig8 --chunk 1/4` (and 2/4 ... 4/4).
defaults:
  - override /backbone: mobilenet
  - override /head: linear

run_name: paper_fig8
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
      pooling: avg,max
