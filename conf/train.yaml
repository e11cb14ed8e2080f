# `imitcli train`: the DAgger run of Algorithm 1 (the main job; `make train` runs this default).
# MobileNet v1 + avg pooling + linear heads + beta0 = 0.7 on the overtake scene, with the offline
# perception module (pretrained on the first run, found by its content key after that).
defaults:
  - scene: overtake
  - camera: default
  - expert: autopilot
  - backbone: nature_cnn
  - pooling: avg
  - head: linear
  - perception: default
  - dagger: default
  - _self_

seed: 0
run_name: train
resume: null
threads: 0

hydra:
  run:
    dir: runs/${run_name}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: runs/sweep_${now:%Y%m%d-%H%M%S}
    # imitcli.dirname: one folder even when a value is a path; long names end in a hash
    subdir: ${hydra:job.num}_${imitcli.dirname:${hydra:job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [hydra.sweep.dir, hydra.run.dir, hydra/launcher]
  # .hydra for a new run; null for a folder that holds one: its saved config is never rewritten
  output_subdir: ${imitcli.hydra_subdir:'.hydra'}
