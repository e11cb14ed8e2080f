# @package _global_
# What sequential training forgets (the paper's limitation): the four tasks one after another, one D
# throughout, plain (dagger.anchor=0) against the EWC-style anchor on the linear ridge heads
# (imitcli.learn.anchor), 3 seeds each: `imitcli sweep +experiment=forgetting`, then
# `imitcli report <sweep>` writes forgetting.csv/.md/.png with the backward transfer of each run.
defaults:
  - override /head: linear

run_name: forgetting
head:
  solver: ridge
dagger:
  scenes: [lane_keep, brake_wall, obstacle, overtake]
  scene_order: sequential
  iterations: 3        # per scene
  frames: 250
  eval_episodes: 2
  eval_frames: 150

hydra:
  sweeper:
    params:
      dagger.anchor: 0.0,1.0
      seed: 0,1,2
