# Four rooms: a 12 x 12 m square split into four 6 x 6 m rooms, each wall with one 1.2 m door.
name: four_rooms
description: >-
  Four 6 x 6 m rooms in a 12 x 12 m square, joined in a ring by four 1.2 m doors (one in each
  inner wall half); a pillar in two of the rooms.
arena: {width: 12.0, height: 12.0, boundary: true, wall_thickness: 0.1}
agents: [12]
obstacles:
  # Vertical inner wall x = 6 with doors y in [2.0, 3.2] and [8.8, 10.0] (segment boxes are
  # extended by half the thickness, hence the 0.05 m offsets at the door edges).
  - {type: polyline, thickness: 0.1, points: [[6.0, 0.0], [6.0, 1.95]]}
  - {type: polyline, thickness: 0.1, points: [[6.0, 3.25], [6.0, 8.75]]}
  - {type: polyline, thickness: 0.1, points: [[6.0, 10.05], [6.0, 12.0]]}
  # Horizontal inner wall y = 6 with doors x in [2.0, 3.2] and [8.8, 10.0].
  - {type: polyline, thickness: 0.1, points: [[0.0, 6.0], [1.95, 6.0]]}
  - {type: polyline, thickness: 0.1, points: [[3.25, 6.0], [8.75, 6.0]]}
  - {type: polyline, thickness: 0.1, points: [[10.05, 6.0], [12.0, 6.0]]}
  - {type: circle, center: [3.0, 9.0], radius: 0.35}
  - {type: circle, center: [9.0, 3.0], radius: 0.35}
pairing: random
nodes:
  # Lower-left room
  - [1.0, 1.0]
  - [3.0, 1.2]
  - [5.0, 1.0]
  - [1.2, 4.0]
  - [4.5, 4.5]
  # Lower-right room
  - [7.0, 1.0]
  - [11.0, 1.0]
  - [7.2, 4.2]
  - [10.8, 4.8]
  - [9.0, 5.0]
  # Upper-left room
  - [1.0, 7.2]
  - [4.8, 7.5]
  - [1.2, 11.0]
  - [3.2, 10.9]
  - [5.0, 11.0]
  # Upper-right room
  - [7.0, 7.0]
  - [9.2, 7.3]
  - [11.0, 8.0]
  - [7.2, 11.0]
  - [10.8, 11.0]
