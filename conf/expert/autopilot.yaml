# Ground-truth autopilot: pure pursuit on the right-lane centreline, passes obstacles, brakes.
kind: autopilot
lookahead_m: 0.45
cruise_throttle: 0.6
steer_gain: 1.0
pass_clearance_m: 0.06
pass_ahead_m: 1.2
pass_behind_m: 0.55
ramp_m: 0.7
brake_distance_m: 0.25
slow_zone_m: 0.5
min_throttle: 0.08
foresight_m: 0.8     # looks this far along its own path: steers harder or brakes before what it would touch
evade_throttle: 0.3  # at most this throttle while it steers away
