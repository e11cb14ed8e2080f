# `imitcli describe`: the composed model as JSON (no run directory).
defaults:
  - backbone: mobilenet
  - pooling: avg
  - head: linear
  - perception: default
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
