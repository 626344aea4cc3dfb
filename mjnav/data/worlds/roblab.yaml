# Roblab: a robotics lab full of small obstacles (table legs, chair bases, posts, bins).
name: roblab
description: >-
  A 15 x 10 m lab in two parts joined by a door and a wide opening; tables appear to the lidar as
  four 6 cm legs, chairs as 45 cm boxes, plus thin posts, bins, shelves and a robot-arm base.
  Robots fit between table legs.
arena: {width: 15.0, height: 10.0, boundary: true, wall_thickness: 0.1}
agents: [14, 1, 2, 4, 8]
obstacles:
  # Partition at x = 10: a 1.2 m door (y in [2.0, 3.2]) and a 2.5 m opening above y = 7.5.
  - {type: polyline, thickness: 0.1, points: [[10.0, 0.0], [10.0, 1.95]]}
  - {type: polyline, thickness: 0.1, points: [[10.0, 3.25], [10.0, 7.5]]}
  # Table A (1.6 x 0.8 m centred at (2.5, 7.8)): legs only.
  - {type: circle, center: [1.75, 7.45], radius: 0.03}
  - {type: circle, center: [3.25, 7.45], radius: 0.03}
  - {type: circle, center: [1.75, 8.15], radius: 0.03}
  - {type: circle, center: [3.25, 8.15], radius: 0.03}
  # Table B (centred at (6.0, 7.8)).
  - {type: circle, center: [5.25, 7.45], radius: 0.03}
  - {type: circle, center: [6.75, 7.45], radius: 0.03}
  - {type: circle, center: [5.25, 8.15], radius: 0.03}
  - {type: circle, center: [6.75, 8.15], radius: 0.03}
  # Table C (centred at (2.5, 3.5)).
  - {type: circle, center: [1.75, 3.15], radius: 0.03}
  - {type: circle, center: [3.25, 3.15], radius: 0.03}
  - {type: circle, center: [1.75, 3.85], radius: 0.03}
  - {type: circle, center: [3.25, 3.85], radius: 0.03}
  # Workbench D (2.0 x 0.8 m centred at (12.5, 1.0)) in the right part.
  - {type: circle, center: [11.55, 0.65], radius: 0.03}
  - {type: circle, center: [13.45, 0.65], radius: 0.03}
  - {type: circle, center: [11.55, 1.35], radius: 0.03}
  - {type: circle, center: [13.45, 1.35], radius: 0.03}
  # Table E (centred at (12.5, 5.0)).
  - {type: circle, center: [11.75, 4.65], radius: 0.03}
  - {type: circle, center: [13.25, 4.65], radius: 0.03}
  - {type: circle, center: [11.75, 5.35], radius: 0.03}
  - {type: circle, center: [13.25, 5.35], radius: 0.03}
  # Chairs.
  - {type: box, center: [2.2, 6.85], size: [0.45, 0.45], angle: 15}
  - {type: box, center: [3.0, 8.8], size: [0.45, 0.45], angle: -10}
  - {type: box, center: [6.3, 6.85], size: [0.45, 0.45], angle: 5}
  - {type: box, center: [5.6, 8.8], size: [0.45, 0.45], angle: 25}
  - {type: box, center: [2.5, 4.5], size: [0.45, 0.45]}
  - {type: box, center: [12.2, 4.05], size: [0.45, 0.45], angle: 20}
  - {type: box, center: [13.0, 6.0], size: [0.45, 0.45], angle: -30}
  # Shelves against the walls.
  - {type: box, center: [6.0, 0.2], size: [2.4, 0.4]}
  - {type: box, center: [0.2, 5.5], size: [0.4, 1.6]}
  - {type: box, center: [14.8, 8.5], size: [0.4, 2.0]}
  # Thin posts, bins, a robot-arm base and parked robots/boxes.
  - {type: circle, center: [8.0, 5.0], radius: 0.05}
  - {type: circle, center: [4.5, 5.5], radius: 0.05}
  - {type: circle, center: [8.3, 8.0], radius: 0.05}
  - {type: circle, center: [9.55, 9.55], radius: 0.15}
  - {type: circle, center: [0.45, 9.55], radius: 0.15}
  - {type: circle, center: [10.45, 9.0], radius: 0.15}
  - {type: circle, center: [14.0, 3.0], radius: 0.25}
  - {type: box, center: [8.5, 2.6], size: [0.3, 0.3], angle: 45}
  - {type: box, center: [11.0, 8.3], size: [0.5, 0.3]}
  - {type: box, center: [6.0, 3.6], size: [0.35, 0.35], angle: 10}
pairing: random
nodes:
  # Left part
  - [0.8, 1.0]
  - [3.0, 1.5]
  - [5.2, 1.9]
  - [7.2, 1.5]
  - [9.3, 1.0]
  - [1.0, 2.8]
  - [4.6, 3.8]
  - [7.4, 3.8]
  - [9.2, 4.5]
  - [1.2, 4.6]
  - [3.4, 5.8]
  - [6.0, 5.6]
  - [8.8, 6.5]
  - [0.8, 8.5]
  - [4.2, 9.3]
  - [7.6, 9.2]
  - [9.3, 8.0]
  # Right part
  - [10.8, 1.0]
  - [14.3, 1.5]
  - [11.0, 3.0]
  - [12.8, 2.9]
  - [11.0, 6.5]
  - [14.1, 5.3]
  - [12.5, 7.6]
  - [13.8, 9.4]
  - [12.0, 9.3]
