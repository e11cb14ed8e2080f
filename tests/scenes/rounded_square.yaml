# A scene written for the tests that no shipped config names: a closed rounded square (four
# 90-degree bends of radius 0.9 m) with two obstacles in the right lane, in new colours. The
# perception never renders it while pretraining; tests/test_gym_env.py loads it, and the README's
# unseen-scene figures train DAgger on it.
name: rounded_square
description: closed rounded square, four 90-degree bends, two obstacles in the right lane; new colours
track:
  closed: true
  lanes: 2
  lane_width: 0.45
  start: {x: 0.0, y: 0.0, heading_deg: 0.0}
  segments:
    - {type: straight, length: 2.6}
    - {type: arc, radius: 0.9, angle_deg: 90}
    - {type: straight, length: 2.6}
    - {type: arc, radius: 0.9, angle_deg: 90}
    - {type: straight, length: 2.6}
    - {type: arc, radius: 0.9, angle_deg: 90}
    - {type: straight, length: 2.6}
    - {type: arc, radius: 0.9, angle_deg: 90}
markings: {width: 0.02, dash: 0.2, gap: 0.1, centre: true, edges: true}
colours:
  road: [0.16, 0.18, 0.24]
  verge: [0.55, 0.35, 0.28]
  markings: [0.92, 0.92, 0.98]
  arena: [0.80, 0.75, 0.55]
  obstacles: [0.15, 0.55, 0.85]
textures: {road: plain, verge: stripes, arena: noise}
arena: {margin: 0.5, height: 0.3, thickness: 0.05}
walls: []
obstacles:
  - {s: 1.4, lane: right, size: [0.2, 0.15, 0.15]}
  - {s: 8.0, lane: right, size: [0.2, 0.15, 0.15]}
objects:
  - {s: 4.5, side: left, distance: 0.2, shape: cylinder, size: [0.1, 0.1, 0.25], colour: [0.95, 0.8, 0.1]}
  - {s: 11.0, side: right, distance: 0.15, shape: box, size: [0.2, 0.12, 0.18], colour: [0.9, 0.9, 0.9]}
starts:
  - {s: 0.0}
  - {s: 6.0, offset: 0.05, heading_deg: 5}
# Named conditions (the paper's 10 environment conditions): light direction and colour, ambient /
# diffuse / specular coefficients, sky colour, exposure, and colour or texture changes of surfaces.
conditions:
  noon:
    light_direction: [0.2, 0.1, 1.0]
    light_colour: [1.0, 1.0, 1.0]
    ambient: 0.6
    diffuse: 0.4
    specular: 0.05
    sky: [0.62, 0.78, 0.95]
  morning:
    light_direction: [1.0, 0.4, 0.7]
    light_colour: [1.0, 0.96, 0.88]
    ambient: 0.55
    diffuse: 0.45
    sky: [0.70, 0.82, 0.95]
  dawn:
    light_direction: [1.0, -0.3, 0.25]
    light_colour: [1.0, 0.75, 0.55]
    ambient: 0.4
    diffuse: 0.5
    sky: [0.95, 0.72, 0.55]
    brightness: 0.85
  dusk:
    light_direction: [-1.0, 0.3, 0.2]
    light_colour: [1.0, 0.6, 0.4]
    ambient: 0.35
    diffuse: 0.45
    sky: [0.55, 0.40, 0.55]
    brightness: 0.75
  overcast:
    light_direction: [0.0, 0.0, 1.0]
    light_colour: [0.9, 0.92, 0.95]
    ambient: 0.8
    diffuse: 0.15
    specular: 0.0
    sky: [0.72, 0.74, 0.76]
  night_lamps:
    light_direction: [0.3, 0.3, 1.0]
    light_colour: [1.0, 0.85, 0.55]
    ambient: 0.2
    diffuse: 0.55
    sky: [0.05, 0.06, 0.12]
    brightness: 0.6
  low_sun_left:
    light_direction: [0.2, 1.0, 0.25]
    light_colour: [1.0, 0.9, 0.75]
    ambient: 0.45
    diffuse: 0.6
    specular: 0.1
    shadow: true
    sky: [0.80, 0.80, 0.85]
  low_sun_right:
    light_direction: [0.2, -1.0, 0.25]
    light_colour: [1.0, 0.9, 0.75]
    ambient: 0.45
    diffuse: 0.6
    specular: 0.1
    shadow: true
    sky: [0.80, 0.80, 0.85]
  wet_road:
    light_direction: [0.3, 0.2, 1.0]
    ambient: 0.55
    diffuse: 0.3
    specular: 0.4
    sky: [0.58, 0.62, 0.66]
    colours:
      road: [0.14, 0.14, 0.16]
      verge: [0.26, 0.40, 0.24]
    textures:
      road: noise
  autumn:
    light_direction: [0.5, 0.5, 0.8]
    light_colour: [1.0, 0.92, 0.8]
    ambient: 0.55
    diffuse: 0.4
    sky: [0.75, 0.78, 0.85]
    colours:
      verge: [0.62, 0.45, 0.20]
      objects: [0.70, 0.30, 0.10]
    textures:
      verge: gravel
  bright_haze:
    light_direction: [0.0, 0.3, 1.0]
    ambient: 0.75
    diffuse: 0.35
    sky: [0.92, 0.93, 0.95]
    brightness: 1.2
    colours:
      walls: [0.92, 0.90, 0.86]
  worn_paint:
    light_direction: [0.2, 0.1, 1.0]
    ambient: 0.6
    diffuse: 0.4
    sky: [0.62, 0.78, 0.95]
    colours:
      road: [0.34, 0.33, 0.32]
      markings: [0.78, 0.76, 0.62]
    textures:
      road: gravel
      walls: stripes
