# Ground-truth autopilot: pure pursuit on the right-lane centreline, passes obstacles, brakes.
kind: autopilot
lookahead_m: 0.45
cruise_throttle: 0.6
steer_gain: 1.0
pass_lateral: 0.75
pass_ahead_m: 1.6
pass_behind_m: 0.5
brake_distance_m: 0.45
