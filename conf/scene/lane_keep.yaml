# The 'lane_keep' scene (scenes/lane_keep.yaml).
name: lane_keep
condition: noon
start: 0
