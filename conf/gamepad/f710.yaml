# Logitech F710 in XInput mode (switch on the back at X), as Linux's xpad driver reports it:
# axes 0 LX, 1 LY, 2 LT, 3 RX, 4 RY, 5 RT; buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB, 6 Back, 7 Start.
# The right stick steers with fractional values, the left stick pushed forward sets the throttle.
name: f710
device: null
steer_axis: 3
steer_invert: false
throttle_axis: 1
throttle_invert: true
throttle_range: half
deadzone: 0.05
estop_button: 1   # B (red): ESTOP at once, latched
arm_button: 7     # Start: re-arm (throttle stick at rest)
end_button: 3     # Y: end the iteration now
pause_button: 2   # X: pause / resume
