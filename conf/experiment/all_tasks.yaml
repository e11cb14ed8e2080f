# @package _global_
# One agent for the paper's four tasks (lane keeping, braking at a wall, driving around an obstacle,
# overtaking): interleaved multi-scene DAgger (imitcli.learn.dagger), one training rollout per scene
# per iteration, the default perception and heads: `imitcli train +experiment=all_tasks` (one run, seed 0)
# or `imitcli sweep +experiment=all_tasks` (seeds 0, 1, 2).
run_name: all_tasks
dagger:
  scenes: [lane_keep, brake_wall, obstacle, overtake]
  scene_order: interleaved
  iterations: 10

hydra:
  sweeper:
    params:
      seed: 0,1,2
