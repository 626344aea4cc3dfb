"""Stage 2, sim: the robot, the dynamics models (``dynamics``: Planar and Wheeled strategies), the
MjSpec scene, lidar, collisions, rewards, randomization, the observation layout (``observation``),
the typed per-agent state (``state``) and the batched multi-agent MJX environment (``NavEnv``), with
a playground-style registry (``registry.load``, exported as ``mjnav.load``)."""
