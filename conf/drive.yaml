# `imitcli drive`: one episode with the autopilot, or with a saved policy (drive.policy=...).
defaults:
  - scene: overtake
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
threads: 0
device: auto    # auto | cpu | cuda: where the networks run (auto: a CUDA GPU where torch sees one)
run_name: drive
drive:
  frames: 2000
  policy: null
  video: true
  video_format: avi
  runtime: torch        # a .pt policy's perception: torch | onnx (its exported graph in onnxruntime)

hydra:
  run:
    dir: runs/${run_name}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: runs/sweep_${now:%Y%m%d-%H%M%S}
    subdir: ${hydra:job.num}_${hydra:job.override_dirname}
  job:
    chdir: false
  output_subdir: .hydra
