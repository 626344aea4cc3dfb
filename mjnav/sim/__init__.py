"""Stage 2, sim: the robot, the MjSpec scene, lidar, collisions, rewards, randomization and the
batched multi-agent MJX environment (``NavEnv``), with a playground-style registry (``load``)."""
