# @package _global_
# A tiny run (32x32 input, a few frames and iterations) that finishes in well under a minute.
# `imitcli train +experiment=smoke`; CI and the tests run it.
defaults:
  - override /camera: small

run_name: smoke
backbone:
  input_size: 32
perception:
  images_per_condition: 8
  bn_images: 64
  epochs: 2
  holdout_conditions: 1
dagger:
  iterations: 4
  frames: 30
  eval_episodes: 2
  eval_frames: 20
