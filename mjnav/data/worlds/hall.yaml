# Hall: a large 20 x 15 m hall whose walls form dead ends that open towards likely goals.
name: hall
description: >-
  A 20 x 15 m hall with three dead ends - an 9 m deep C-shaped pocket in the middle opening to the
  left, a smaller C opening to the right in the upper band and an L-shaped corner pocket - plus a
  bay on the bottom wall and a few pillars. Greedy goal-seeking drives into the pockets.
arena: {width: 20.0, height: 15.0, boundary: true, wall_thickness: 0.1}
agents: [16, 1, 2, 4, 8]
obstacles:
  # Central C, open to the left: inside x in [5.1, 13.9], y in [5.6, 9.4].
  - {type: polyline, thickness: 0.2, points: [[5.0, 9.5], [14.0, 9.5], [14.0, 5.5], [5.0, 5.5]]}
  # Upper C, open to the right: inside x in [7.1, 11], y in [11.1, 13.4].
  - {type: polyline, thickness: 0.2, points: [[11.0, 11.0], [7.0, 11.0], [7.0, 13.5], [11.0, 13.5]]}
  # L-shaped pocket in the upper-right corner, entered from below through x in [18.6, 20].
  - {type: polyline, thickness: 0.2, points: [[16.5, 15.0], [16.5, 11.5], [18.5, 11.5]]}
  # Bay on the bottom wall, x in [8.1, 10.4], 3 m deep.
  - {type: polyline, thickness: 0.2, points: [[8.0, 0.0], [8.0, 3.0]]}
  - {type: polyline, thickness: 0.2, points: [[10.5, 0.0], [10.5, 3.0]]}
  # Pillars.
  - {type: circle, center: [2.5, 3.0], radius: 0.4}
  - {type: circle, center: [2.5, 12.0], radius: 0.4}
  - {type: box, center: [17.5, 7.5], size: [0.8, 0.8]}
  - {type: box, center: [13.5, 2.0], size: [1.2, 0.6], angle: 20}
pairing: random
nodes:
  # Left part (x < 5)
  - [1.0, 1.0]
  - [1.0, 5.0]
  - [1.0, 10.0]
  - [1.0, 14.0]
  - [3.5, 7.5]
  - [4.0, 1.8]
  # Bottom band (y < 5.4), one node inside the bay
  - [5.8, 1.0]
  - [9.25, 1.2]
  - [12.0, 3.4]
  - [6.5, 4.3]
  - [11.0, 4.5]
  # Right part (x > 14)
  - [15.5, 1.0]
  - [19.0, 1.0]
  - [19.0, 4.5]
  - [15.5, 7.5]
  - [19.0, 7.5]
  - [19.0, 10.5]
  # Inside the central C (dead end)
  - [7.0, 7.5]
  - [12.5, 7.5]
  # Upper band (y > 9.6), one node inside the upper C
  - [5.0, 12.5]
  - [9.0, 12.25]
  - [13.0, 12.5]
  - [14.5, 10.5]
  - [6.0, 14.3]
  # Inside the corner pocket
  - [18.2, 13.5]
