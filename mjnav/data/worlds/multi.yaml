# Multi: an intersection whose four arms each end in a bottleneck, leading to rooms with
# hall-like dead-end annexes. Four groups cross to the opposite room.
name: multi
description: >-
  30 x 30 m: a central crossing of 3 m corridors (intersection) whose four arms end in 1.0 m gaps
  (bottlenecks) opening into four 8 x 14 m rooms; each room has a door to an 8 x 8 m corner annex
  with a U-turn stub wall and a pillar (hall-like dead ends). Group k starts in one room and has
  its goals in the opposite room (west <-> east, south <-> north). Rotationally symmetric.
arena: {width: 30.0, height: 30.0, boundary: true, wall_thickness: 0.1}
agents: [24]
obstacles:
  # Intersection: solid blocks leaving the corridors x in [13.5, 16.5] and y in [13.5, 16.5]
  # between the rooms (x or y in [8, 22]).
  - {type: box, center: [10.75, 10.75], size: [5.5, 5.5]}
  - {type: box, center: [19.25, 10.75], size: [5.5, 5.5]}
  - {type: box, center: [10.75, 19.25], size: [5.5, 5.5]}
  - {type: box, center: [19.25, 19.25], size: [5.5, 5.5]}
  # Bottlenecks: 1.0 m gaps at the outer end of each arm.
  - {type: box, center: [8.2, 14.0], size: [0.4, 1.0]}     # west
  - {type: box, center: [8.2, 16.0], size: [0.4, 1.0]}
  - {type: box, center: [21.8, 14.0], size: [0.4, 1.0]}    # east
  - {type: box, center: [21.8, 16.0], size: [0.4, 1.0]}
  - {type: box, center: [14.0, 8.2], size: [1.0, 0.4]}     # south
  - {type: box, center: [16.0, 8.2], size: [1.0, 0.4]}
  - {type: box, center: [14.0, 21.8], size: [1.0, 0.4]}    # north
  - {type: box, center: [16.0, 21.8], size: [1.0, 0.4]}
  # South-west annex [0, 8]^2: 2 m door (x in [3, 5]) into the west room, solid towards the south room.
  - {type: polyline, thickness: 0.2, points: [[0.0, 8.0], [2.9, 8.0]]}
  - {type: polyline, thickness: 0.2, points: [[5.1, 8.0], [8.0, 8.0], [8.0, 0.0]]}
  - {type: polyline, thickness: 0.2, points: [[8.0, 4.0], [3.0, 4.0]]}    # U-turn stub
  # South-east annex: door (y in [3, 5]) into the south room.
  - {type: polyline, thickness: 0.2, points: [[22.0, 0.0], [22.0, 2.9]]}
  - {type: polyline, thickness: 0.2, points: [[22.0, 5.1], [22.0, 8.0], [30.0, 8.0]]}
  - {type: polyline, thickness: 0.2, points: [[26.0, 8.0], [26.0, 3.0]]}
  # North-east annex: door (x in [25, 27]) into the east room.
  - {type: polyline, thickness: 0.2, points: [[30.0, 22.0], [27.1, 22.0]]}
  - {type: polyline, thickness: 0.2, points: [[24.9, 22.0], [22.0, 22.0], [22.0, 30.0]]}
  - {type: polyline, thickness: 0.2, points: [[22.0, 26.0], [27.0, 26.0]]}
  # North-west annex: door (y in [25, 27]) into the north room.
  - {type: polyline, thickness: 0.2, points: [[8.0, 30.0], [8.0, 27.1]]}
  - {type: polyline, thickness: 0.2, points: [[8.0, 24.9], [8.0, 22.0], [0.0, 22.0]]}
  - {type: polyline, thickness: 0.2, points: [[4.0, 22.0], [4.0, 27.0]]}
  # Pillars: one in each room facing its bottleneck, one in each annex.
  - {type: circle, center: [4.0, 15.0], radius: 0.5}
  - {type: circle, center: [15.0, 4.0], radius: 0.5}
  - {type: circle, center: [26.0, 15.0], radius: 0.5}
  - {type: circle, center: [15.0, 26.0], radius: 0.5}
  - {type: circle, center: [2.0, 2.0], radius: 0.4}
  - {type: circle, center: [28.0, 2.0], radius: 0.4}
  - {type: circle, center: [28.0, 28.0], radius: 0.4}
  - {type: circle, center: [2.0, 28.0], radius: 0.4}
pairing: groups
groups:
  - starts: [[1.2, 11], [2.8, 11], [1.2, 13], [2.8, 13], [1.2, 17], [2.8, 17], [1.2, 19], [2.8, 19]]  # west
    goals: [[28.8, 19], [27.2, 19], [28.8, 17], [27.2, 17], [28.8, 13], [27.2, 13], [28.8, 11], [27.2, 11]]
  - starts: [[19, 1.2], [19, 2.8], [17, 1.2], [17, 2.8], [13, 1.2], [13, 2.8], [11, 1.2], [11, 2.8]]  # south
    goals: [[11, 28.8], [11, 27.2], [13, 28.8], [13, 27.2], [17, 28.8], [17, 27.2], [19, 28.8], [19, 27.2]]
  - starts: [[28.8, 19], [27.2, 19], [28.8, 17], [27.2, 17], [28.8, 13], [27.2, 13], [28.8, 11], [27.2, 11]]  # east
    goals: [[1.2, 11], [2.8, 11], [1.2, 13], [2.8, 13], [1.2, 17], [2.8, 17], [1.2, 19], [2.8, 19]]
  - starts: [[11, 28.8], [11, 27.2], [13, 28.8], [13, 27.2], [17, 28.8], [17, 27.2], [19, 28.8], [19, 27.2]]  # north
    goals: [[19, 1.2], [19, 2.8], [17, 1.2], [17, 2.8], [13, 1.2], [13, 2.8], [11, 1.2], [11, 2.8]]
