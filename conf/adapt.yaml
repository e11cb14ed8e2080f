# `imitcli adapt SOURCE_MODEL`: AdaBN (Li et al. 2016). The perception's BatchNorm running
# statistics are re-estimated on unlabelled frames of a new look; every weight stays as it is.
# Exactly one frame source: adapt.video=FILE, adapt.folder=DIR, or adapt.scene=NAME adapt.condition=NAME
# (rendered with the camera below). No run directory: the output goes to adapt.out or next to the source.
defaults:
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
threads: 0
adapt:
  video: null
  folder: null
  scene: null
  condition: null
  frames: 500
  batch_size: 64
  out: null
