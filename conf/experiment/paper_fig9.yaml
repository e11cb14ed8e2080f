# @package _global_
# Figure 9 of the paper at the paper's scale: beta = beta0^(i-1) for beta0 = 0.5, 0.7, 0.95 on the
# default perception + average pooling + one dense layer per head; 15 iterations of 300 frames, 6
# evaluation episodes of 200 frames after each, 24 seeds (72 runs; one took 3:04 on 2 cores, so about 3.7 hours):
# `imitcli sweep +experiment=paper_fig9 --chunk 1/6` (and 2/6 ... 6/6, on any machines).
defaults:
  - override /pooling: avg
  - override /head: linear

run_name: paper_fig9
dagger:
  iterations: 15
  frames: 300
  eval_episodes: 6
  eval_frames: 200

hydra:
  sweeper:
    params:  # seed first: the grid is seed-major, so each --chunk holds whole seeds of every variant, paired
      seed: range(0,24)
      dagger.beta0: 0.5,0.7,0.95
