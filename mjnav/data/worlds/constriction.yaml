# Constriction: two lanes funnel into one 1.1 m corridor, so the groups have to merge like a zip.
name: constriction
description: >-
  Two 3 m lanes (separated by a 5 m divider) funnel over 3 m into a single 1.1 m wide, 3 m long
  corridor that opens into an exit room. Group 0 starts in the upper lane, group 1 in the lower
  one; both have to merge into the corridor and then reach the upper/lower half of the exit room.
arena: {width: 14.0, height: 6.0, boundary: true, wall_thickness: 0.1}
agents: [8]
obstacles:
  - {type: polyline, thickness: 0.1, points: [[0.0, 3.0], [5.0, 3.0]]}              # lane divider
  # Funnel, corridor (y in [2.45, 3.55] for x in [8, 11]) and the walls closing the dead space.
  - {type: polyline, thickness: 0.1, points: [[5.0, 6.0], [8.0, 3.6], [11.0, 3.6], [11.0, 6.0]]}
  - {type: polyline, thickness: 0.1, points: [[5.0, 0.0], [8.0, 2.4], [11.0, 2.4], [11.0, 0.0]]}
pairing: groups
groups:
  - starts: [[0.8, 3.8], [0.8, 5.2], [2.2, 3.8], [2.2, 5.2], [3.6, 3.8], [3.6, 5.2]]
    goals: [[12.0, 3.8], [12.0, 5.2], [13.2, 3.8], [13.2, 5.2]]
  - starts: [[0.8, 0.8], [0.8, 2.2], [2.2, 0.8], [2.2, 2.2], [3.6, 0.8], [3.6, 2.2]]
    goals: [[12.0, 0.8], [12.0, 2.2], [13.2, 0.8], [13.2, 2.2]]
