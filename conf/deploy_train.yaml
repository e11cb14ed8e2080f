# `imitcli deploy --train`: DAgger (Algorithm 1) with a person on a gamepad as the expert, on the
# robot (camera + board) or, with --sim, on the simulator (sim-in-the-loop rehearsal). The heads
# retrain between iterations; AEF is Eq. 2 against --reference-policy or the filtered labels.
defaults:
  - scene: overtake
  - camera: default
  - expert: autopilot      # the scripted person's autopilot (sim-in-the-loop)
  - backbone: nature_cnn
  - pooling: avg
  - head: linear
  - perception: default
  - dagger: default
  - gamepad: f710
  - _self_

seed: 0
run_name: onrobot
threads: 0

person:
  delay_s: 0.25
  steer_noise: 0.08
  throttle_noise: 0.03
  noise_tau_s: 0.5
  jitter: 0.02
  seed: 0
  presses: []

onrobot:
  world: robot
  person: gamepad
  camera: "0"
  port: null
  dry_run: false
  rate: 10.0
  max_throttle: 1.0
  arm: false
  boot_wait: 1.5
  cutoff_hz: 1.5
  reference_policy: null
  start_policy: null
  start_paused: false
  gamepad_wait_s: 30.0
  adapt_frames: 0      # --adapt-frames N: AdaBN on N camera frames before DAgger

hydra:
  run:
    dir: runs/${run_name}_${now:%Y%m%d-%H%M%S}
  job:
    chdir: false
  # .hydra for a new run; null for a folder that holds one: its saved config is never rewritten
  output_subdir: ${imitcli.hydra_subdir:'.hydra'}
