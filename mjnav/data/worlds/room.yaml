# Room: one 8 x 7 m room with a few obstacles of medium size.
name: room
description: >-
  One 8 x 7 m room with a central table, a cabinet against a wall, a pillar and a rotated crate;
  nodes spread over the free floor.
arena: {width: 8.0, height: 7.0, boundary: true, wall_thickness: 0.1}
agents: [5]
obstacles:
  - {type: box, center: [4.0, 3.5], size: [1.6, 0.8]}              # table in the middle
  - {type: box, center: [0.3, 5.2], size: [0.6, 1.6]}              # cabinet on the left wall
  - {type: circle, center: [6.0, 5.3], radius: 0.3}                # pillar
  - {type: box, center: [6.1, 1.6], size: [0.8, 0.8], angle: 30}   # crate
  - {type: circle, center: [1.9, 1.5], radius: 0.2}                # bin
pairing: random
nodes:
  - [0.8, 0.7]
  - [3.2, 0.8]
  - [4.8, 0.8]
  - [7.2, 0.7]
  - [0.8, 3.2]
  - [2.3, 3.5]
  - [5.7, 3.5]
  - [7.2, 3.4]
  - [1.8, 6.2]
  - [3.6, 5.6]
  - [4.6, 6.3]
  - [7.2, 6.3]
