# Any joystick: the first stick's X steers, its Y pushed forward sets the throttle; buttons 0-3.
# Run `python -m imitcli.deploy.gamepad` to see which axis and button numbers your pad reports.
name: generic
device: null
steer_axis: 0
steer_invert: false
throttle_axis: 1
throttle_invert: true
throttle_range: half
deadzone: 0.08
estop_button: 0
arm_button: 1
end_button: 2
pause_button: 3
