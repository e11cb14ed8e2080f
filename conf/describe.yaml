# `imitcli describe`: the composed model as JSON (no run directory).
defaults:
  - backbone: nature_cnn
  - pooling: avg
  - head: 1024-8
  - perception: default
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
threads: 0
