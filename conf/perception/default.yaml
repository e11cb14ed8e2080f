# Transfer learning of the perception module (imitcli pretrain) and its content-keyed cache.
checkpoint: null
scenes: [lane_keep, obstacle, brake_wall, overtake]
conditions: null
holdout_conditions: 2
images_per_condition: 4000  # 48,000 images: held-out scene heading R^2 0.691 at 2000, 0.681-0.703 at 3000, 0.685-0.731 over three draws at 4000 (docs/guide/perception.md)
trainable_layers: null   # null: the backbone's default (MobileNet 6, NatureCNN all 4)
random_looks: 0.75
sensor_jitter: true
random_scenes: 16
right_loops: 0.5        # share of the random closed loops that turn right (docs/guide/perception.md)
holdout_scenes: [chicane]
holdout_scene_images: 500
dropout: 0.5
epochs: null             # null: the backbone's default (MobileNet 6, NatureCNN 10)
lr: 0.001
target_weights: [3, 3, 1, 1, 1, 1, 1, 1]  # lateral offset and heading weigh 3x (imitcli.sim.targets.TARGET_NAMES order); null: equal
weight_decay: 0.0001
batch_size: 64
bn_reestimate: auto
bn_images: 1000
lateral_sigma: 0.08
heading_sigma: 0.35
drive_steps: 0          # independent poses: a drive's frames are near-copies, fresh poses are not
left_lane_poses: 0.3     # overtaking states: the autopilot drives there to pass
looks_per_pose: 1
consistency: 0.0
mirror: 0.0             # share of training images flipped left-right with their targets (docs/guide/perception.md)
render_processes: 0     # 0: one per core (the images are the same for any number)
swa: 0.0               # share of the last steps whose weights are averaged; 0.5 reads the held-out scene better but its [noon] policies collided (docs/guide/perception.md)
ridge: null
runtime: torch          # torch | onnx: the perception's exported graph in onnxruntime runs train's rollouts
render_size: null       # height of the pretraining's images (the camera's aspect ratio); null: the camera's (docs/guide/perception.md)
seed: 0
cache_dir: runs/perception_cache
