# The 'obstacle' scene (scenes/obstacle.yaml).
name: obstacle
condition: noon
start: 0
