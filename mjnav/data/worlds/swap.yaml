# Swap: two groups of eight exchange the two ends of a 12 x 5 m room.
name: swap
description: >-
  A 12 x 5 m room; group 0 starts on the left end and must reach the right end, group 1 the
  reverse, so the groups meet head-on in the middle. One group's starts are the other's goals.
arena: {width: 12.0, height: 5.0, boundary: true, wall_thickness: 0.1}
agents: [16]
obstacles: []
pairing: groups
groups:
  - starts: [[1.0, 1.0], [1.0, 2.0], [1.0, 3.0], [1.0, 4.0], [2.0, 1.0], [2.0, 2.0], [2.0, 3.0], [2.0, 4.0]]
    goals: [[11.0, 1.0], [11.0, 2.0], [11.0, 3.0], [11.0, 4.0], [10.0, 1.0], [10.0, 2.0], [10.0, 3.0], [10.0, 4.0]]
  - starts: [[11.0, 1.0], [11.0, 2.0], [11.0, 3.0], [11.0, 4.0], [10.0, 1.0], [10.0, 2.0], [10.0, 3.0], [10.0, 4.0]]
    goals: [[1.0, 1.0], [1.0, 2.0], [1.0, 3.0], [1.0, 4.0], [2.0, 1.0], [2.0, 2.0], [2.0, 3.0], [2.0, 4.0]]
