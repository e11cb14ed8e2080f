scene:
  name: overtake
  condition: noon
  start: 0
camera:
  width: 128
  height: 128
  fov_deg: 75.0
  rate_hz: 10.0
  mount_height_m: 0.12
  pitch_deg: -20.0
  near_m: 0.02
  far_m: 8.0
  renderer: tiny
expert:
  kind: autopilot
  lookahead_m: 0.45
  cruise_throttle: 0.6
  steer_gain: 1.0
  pass_clearance_m: 0.06
  pass_ahead_m: 1.2
  pass_behind_m: 0.55
  ramp_m: 0.7
  brake_distance_m: 0.25
  slow_zone_m: 0.5
  min_throttle: 0.08
  foresight_m: 0.8
  evade_throttle: 0.3
backbone:
  name: nature_cnn
  weights: random
  init: default
  download: false
  input_size: 96
  mean:
  - 0.5
  - 0.5
  - 0.5
  std:
  - 0.5
  - 0.5
  - 0.5
  normalisation: per_frame
pooling:
  kind: avg
head:
  layout: linear
  hidden: []
  scale_hidden: true
  l2: 0.001
  max_iter: 100
  solver: lbfgs
  memory: 0
  slow_weight: 1.0
perception:
  checkpoint: null
  scenes:
  - lane_keep
  - obstacle
  - brake_wall
  - overtake
  conditions: null
  holdout_conditions: 2
  images_per_condition: 4000
  trainable_layers: null
  random_looks: 0.75
  sensor_jitter: true
  random_scenes: 16
  right_loops: 0.5
  holdout_scenes:
  - chicane
  holdout_scene_images: 500
  dropout: 0.5
  epochs: null
  lr: 0.001
  target_weights:
  - 3
  - 3
  - 1
  - 1
  - 1
  - 1
  - 1
  - 1
  weight_decay: 0.0001
  batch_size: 64
  bn_reestimate: auto
  bn_images: 1000
  lateral_sigma: 0.08
  heading_sigma: 0.35
  drive_steps: 0
  left_lane_poses: 0.3
  looks_per_pose: 1
  consistency: 0.0
  mirror: 0.0
  render_processes: 0
  swa: 0.0
  ridge: null
  runtime: torch
  render_size: null
  seed: 0
  cache_dir: runs/perception_cache
dagger:
  iterations: 15
  frames: 300
  rollouts: 1
  beta0: 0.7
  schedule: exponential
  mixing: blend
  gate_lateral_m: 0.15
  gate_heading_deg: 35.0
  eval_episodes: 6
  eval_frames: 200
  throttle: agent
  constant_throttle: 0.6
  keep_frames: false
  world_processes: true
  start_lateral_m: 0.08
  start_heading_deg: 10.0
  start_near_obstacles: 0.0
  conditions: random
  eval_conditions: null
  scenes: []
  scene_order: interleaved
  anchor: 0.0
tracking:
  kind: none
  uri: null
  experiment: imitcli
seed: 2
run_name: paper_fig9
resume: null
init: null
init_data: false
threads: 0
device: auto
