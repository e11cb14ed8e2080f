# A held-out scene for the perception report (perception.holdout_scenes): an open S-shaped road
# with two obstacles and a wall where it ends, in colours no other shipped scene uses. Pretraining
# never renders it; `imitcli pretrain` reports the R^2 of its hypervectors here.
# Convention: s grows in the driving direction; lateral is positive to the left, so the right
# (driving) lane is -lane_width..0. Lengths in metres, angles in degrees, colours RGB in [0, 1].
name: chicane
description: open S-shaped road (left then right bend), two obstacles, a wall at the end; new colours
track:
  closed: false
  lanes: 2
  lane_width: 0.45
  start: {x: 0.0, y: 0.0, heading_deg: 0.0}
  segments:
    - {type: straight, length: 1.5}
    - {type: arc, radius: 1.2, angle_deg: 90}
    - {type: arc, radius: 1.2, angle_deg: -90}
    - {type: straight, length: 2.5}
markings: {width: 0.025, dash: 0.08, gap: 0.16, centre: true, edges: true}
colours:
  road: [0.44, 0.42, 0.40]
  verge: [0.70, 0.60, 0.38]
  markings: [0.95, 0.85, 0.30]
  walls: [0.30, 0.45, 0.70]
  arena: [0.35, 0.28, 0.22]
  obstacles: [0.55, 0.20, 0.60]
textures: {road: gravel, verge: noise, arena: checker}
arena: {margin: 0.5, height: 0.3, thickness: 0.05}
walls:
  - {s: 7.2, height: 0.3, thickness: 0.05, extend: 0.3}
obstacles:
  - {s: 2.4, lane: right, size: [0.2, 0.15, 0.15]}
  - {s: 5.4, lane: right, size: [0.22, 0.14, 0.14]}
objects:
  - {s: 1.0, side: left, distance: 0.2, shape: box, size: [0.15, 0.15, 0.2], colour: [0.95, 0.95, 0.95]}
  - {s: 4.0, side: right, distance: 0.2, shape: cylinder, size: [0.12, 0.12, 0.3], colour: [0.1, 0.6, 0.55]}
starts:
  - {s: 0.3}
  - {s: 3.0, offset: 0.03}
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
