# `imitcli pretrain`: transfer learning of the perception module on simulator scene-state targets.
defaults:
  - backbone: nature_cnn
  - pooling: avg
  - perception: default
  - camera: default
  - expert: autopilot
  - _self_

seed: 0
run_name: pretrain
threads: 0
device: auto    # auto | cpu | cuda: where the networks run (auto: a CUDA GPU where torch sees one)
ship: false             # also copy the checkpoint into the package (make checkpoint)
compare_shipped: false  # pretrain afresh and compare with the shipped checkpoint (make compare-shipped)

hydra:
  run:
    dir: runs/${run_name}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: runs/sweep_${now:%Y%m%d-%H%M%S}
    subdir: ${hydra:job.num}_${hydra:job.override_dirname}
  job:
    chdir: false
  output_subdir: .hydra
