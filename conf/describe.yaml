# `imitcli describe`: the composed model as JSON (no run directory).
defaults:
  - backbone: nature_cnn
  - pooling: avg
  - head: linear
  - perception: default
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
