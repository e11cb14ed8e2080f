# `imitcli evaluate TARGET`: the robustness matrix of one or more policies (see imitcli/commands/evaluate.py).
defaults:
  - camera: default
  - expert: autopilot
  - _self_

threads: 0
device: auto    # auto | cpu | cuda: where the networks run (auto: a CUDA GPU where torch sees one)
evaluate:
  scenes: [overtake]
  conditions: all
  episodes: 6
  frames: 300
  seed: 0
  start_lateral_m: 0.08
  start_heading_deg: 10.0
  world_processes: true
  runtime: torch        # a .pt policy's perception: torch | onnx (its exported graph in onnxruntime)
  out: null
