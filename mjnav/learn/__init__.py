"""Stage 3, learn: training configs and presets, the agent batch, networks, PPO/A2C and DDQN, and the
files of a run (checkpoints, curves, shipped policies)."""
