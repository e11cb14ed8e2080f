# The 'brake_wall' scene (scenes/brake_wall.yaml).
name: brake_wall
condition: noon
start: 0
