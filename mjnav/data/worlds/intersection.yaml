# Intersection: four 3 m wide corridors cross; every group drives to the opposite arm.
name: intersection
description: >-
  A plus-shaped crossing of two 3 m wide, 16 m long corridors. Four groups start at the ends of
  the west, south, east and north arms and must reach the opposite arm, all meeting in the 3 x 3 m
  centre.
arena: {width: 16.0, height: 16.0, boundary: true, wall_thickness: 0.1}
agents: [8, 16]
obstacles:
  # Solid corner blocks leaving the corridors x in [6.5, 9.5] and y in [6.5, 9.5].
  - {type: box, center: [3.25, 3.25], size: [6.5, 6.5]}
  - {type: box, center: [12.75, 3.25], size: [6.5, 6.5]}
  - {type: box, center: [3.25, 12.75], size: [6.5, 6.5]}
  - {type: box, center: [12.75, 12.75], size: [6.5, 6.5]}
pairing: groups
# Group order W, S, E, N so that 8 agents (2 per group) still use all four directions.
groups:
  - starts: [[0.8, 7.2], [0.8, 8.8], [2.2, 7.2], [2.2, 8.8]]      # west -> east
    goals: [[15.2, 7.2], [15.2, 8.8], [13.8, 7.2], [13.8, 8.8]]
  - starts: [[7.2, 0.8], [8.8, 0.8], [7.2, 2.2], [8.8, 2.2]]      # south -> north
    goals: [[7.2, 15.2], [8.8, 15.2], [7.2, 13.8], [8.8, 13.8]]
  - starts: [[15.2, 7.2], [15.2, 8.8], [13.8, 7.2], [13.8, 8.8]]  # east -> west
    goals: [[0.8, 7.2], [0.8, 8.8], [2.2, 7.2], [2.2, 8.8]]
  - starts: [[7.2, 15.2], [8.8, 15.2], [7.2, 13.8], [8.8, 13.8]]  # north -> south
    goals: [[7.2, 0.8], [8.8, 0.8], [7.2, 2.2], [8.8, 2.2]]
