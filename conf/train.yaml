# `imitcli train`: the DAgger run of Algorithm 1 (the main job; `make train` runs this default).
# The offline perception (a NatureCNN pretrained on random looks and layouts on the first run, found by
# its content key after that) + 1024-8 heads (512 -> 4 -> 1 each: a linear pair was 1.3-2.2x the
# expert when trained across looks) + beta0 = 0.7 on the overtake scene, rollouts in random conditions.
defaults:
  - scene: overtake
  - camera: default
  - expert: autopilot
  - backbone: nature_cnn
  - pooling: avg
  - head: 1024-8
  - perception: default
  - dagger: default
  - tracking: none
  - _self_

seed: 0
run_name: train
resume: null
init: null      # a policy file whose heads the run starts from (a driving prior, e.g. +experiment=prior's last)
init_data: false  # with init: D also holds that policy's run's dataset up to its iteration
threads: 0
device: auto    # auto | cpu | cuda: where the networks run (auto: a CUDA GPU where torch sees one)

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
