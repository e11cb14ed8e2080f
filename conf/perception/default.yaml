# Transfer learning of the perception module (imitcli pretrain) and its content-keyed cache.
checkpoint: null
scenes: [lane_keep, obstacle, brake_wall, overtake]
conditions: null
holdout_conditions: 2
images_per_condition: 1000  # 12,000 images: 500 a condition memorised (R^2 on held-out conditions 0.76 vs 0.83)
trainable_layers: null   # null: the backbone's default (MobileNet 6, NatureCNN all 4)
random_looks: 0.75
sensor_jitter: true
random_scenes: 16
holdout_scenes: [chicane]
holdout_scene_images: 500
dropout: 0.5
epochs: null             # null: the backbone's default (MobileNet 6, NatureCNN 10)
lr: 0.001
weight_decay: 0.0001
batch_size: 64
bn_reestimate: auto
bn_images: 1000
lateral_sigma: 0.08
heading_sigma: 0.35
drive_steps: 0          # independent poses: a drive's frames are near-copies, fresh poses are not
ridge: null
seed: 0
cache_dir: runs/perception_cache
