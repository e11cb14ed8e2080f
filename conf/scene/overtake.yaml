# The 'overtake' scene (scenes/overtake.yaml).
name: overtake
condition: noon
start: 0
