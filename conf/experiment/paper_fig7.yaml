# @package _global_
# Figure 7 of the paper at the paper's scale: the head layout (1024, 1024-8, 1024-512, 1024-1024)
# on the default perception + average pooling, beta0 = 0.75; 15 iterations of 300 frames, 6
# evaluation episodes of 200 frames after each, 24 seeds (96 runs; one took 3:04 on 2 cores, so about 5 hours):
# `imitcli sweep +experiment=paper_fig7 --chunk 1/8` (and 2/8 ... 8/8, on any machines).
defaults:
  - override /pooling: avg

run_name: paper_fig7
dagger:
  iterations: 15
  frames: 300
  eval_episodes: 6
  eval_frames: 200
  beta0: 0.75

hydra:
  sweeper:
    params:  # seed first: the grid is seed-major, so each --chunk holds whole seeds of every variant, paired
      seed: range(0,24)
      head: linear,1024-8,1024-512,1024-1024
