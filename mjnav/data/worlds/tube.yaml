# Tube: a long corridor just wide enough for two robots to pass each other.
name: tube
description: >-
  A 10 m long, 1.5 m wide corridor with nodes at both ends; the two agents usually have to drive
  the whole length and pass each other head-on.
arena: {width: 10.0, height: 1.5, boundary: true, wall_thickness: 0.1}
agents: [2]
obstacles: []
pairing: random
nodes:
  # Two nodes at each end, on the centre line (0.75 m from both long walls).
  - [0.6, 0.75]
  - [1.5, 0.75]
  - [8.5, 0.75]
  - [9.4, 0.75]
