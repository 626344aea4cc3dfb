# Example ROS map_server map: a 10 x 8 m building with two rooms and a small side room, 200 x 160 px
# at 0.05 m. Use it as any --world (assets/maps/example.yaml@agents=8), or mjnav import-map.
image: example.pgm
resolution: 0.05
origin: [-2.0, -1.5, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
