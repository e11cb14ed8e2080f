# Forward camera: 128x128 TinyRenderer frames at 10 Hz.
width: 128
height: 128
fov_deg: 75.0
rate_hz: 10.0
mount_height_m: 0.12
pitch_deg: -20.0
near_m: 0.02
far_m: 8.0
renderer: tiny
