# @package _global_
# A tiny run (40x40 input, a few frames and iterations) that finishes in well under a minute.
# `imitcli train +experiment=smoke`; CI and the tests run it.
defaults:
  - override /camera: small

run_name: smoke
backbone:
  input_size: 40
perception:
  images_per_condition: 8
  bn_images: 64
  epochs: 2
  random_scenes: 2
  right_loops: 0.0  # the smoke run's two random layouts as before the default turned half of them right
  holdout_scene_images: 8
  holdout_conditions: 1
dagger:
  iterations: 4
  frames: 30
  eval_episodes: 2
  eval_frames: 20
