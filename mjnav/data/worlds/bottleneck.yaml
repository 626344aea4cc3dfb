# Bottleneck: all agents must pass from one room to the other through a 0.9 m gap.
name: bottleneck
description: >-
  Two 6 x 6 m rooms separated by a 0.2 m wall with a single 0.9 m gap in its middle; every agent
  starts in the left room and has its goal in the right room, so they have to queue through the
  gap one at a time.
arena: {width: 12.0, height: 6.0, boundary: true, wall_thickness: 0.1}
agents: [4, 8]
obstacles:
  # Wall at x = 6 (x in [5.9, 6.1]) with the gap y in [2.55, 3.45].
  - {type: box, center: [6.0, 1.275], size: [0.2, 2.55]}
  - {type: box, center: [6.0, 4.725], size: [0.2, 2.55]}
pairing: groups
groups:
  - starts: [[1.0, 0.9], [1.0, 2.3], [1.0, 3.7], [1.0, 5.1],
             [2.4, 0.9], [2.4, 2.3], [2.4, 3.7], [2.4, 5.1],
             [3.8, 0.9], [3.8, 2.3], [3.8, 3.7], [3.8, 5.1]]
    goals: [[8.2, 0.9], [8.2, 2.3], [8.2, 3.7], [8.2, 5.1],
            [9.6, 0.9], [9.6, 2.3], [9.6, 3.7], [9.6, 5.1],
            [11.0, 0.9], [11.0, 2.3], [11.0, 3.7], [11.0, 5.1]]
