# @package _global_
# A driving prior: one agent trained by interleaved multi-scene DAgger over 16 procedural training
# layouts (imitcli.sim.procedural: seeds no test layout uses), one rollout per layout per iteration,
# each in a random look. `imitcli train +experiment=prior`; then `imitcli train init=<its last policy>
# scene.name=<a new track>` starts DAgger there from it, and `imitcli evaluate <run>
# "evaluate.scenes=[procedural:20]"` measures it zero-shot on test layouts.
run_name: prior
dagger:
  scenes: [procedural:train:16]
  scene_order: interleaved
  iterations: 10
  eval_episodes: 1
