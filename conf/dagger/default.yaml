# Algorithm 1 of the paper: beta = beta0^(i-1), the expert labels every visited frame.
iterations: 15
frames: 300
rollouts: 1          # the f frames of an iteration come from this many episodes, each from its own start (1: the paper's)
beta0: 0.7
schedule: exponential   # exponential | linear | constant
mixing: blend           # blend | sample | gated
gate_lateral_m: 0.15
gate_heading_deg: 35.0
eval_episodes: 3
eval_frames: 200
throttle: agent         # agent (the safety head) | constant (the paper's simulation)
constant_throttle: 0.6
keep_frames: false
world_processes: true   # E + 1 world processes render while the CNN runs: faster; the last bits differ (docs: World processes)
start_lateral_m: 0.08
start_heading_deg: 10.0
start_near_obstacles: 0.0  # share of training starts 0.25-1 m before an obstacle (evading is learnt there)
# Looks of the training rollouts: random (a fresh draw per rollout from the scene's conditions less
# the perception's held-out ones), a condition name, or a list ([noon] is the paper's setting).
conditions: random
eval_conditions: null   # null: scene.condition; or a name, or a list taken in turn by the episodes
# Several scenes in one run (imitcli.learn.dagger): [] keeps the one scene.name.
scenes: []
scene_order: interleaved   # interleaved: one rollout per scene per iteration | sequential: N iterations per scene in turn
anchor: 0.0                # sequential: EWC-style anchor lambda on finished scenes' linear ridge heads (0: plain)
