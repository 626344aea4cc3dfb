"""Stage 3, learn: training configs and presets, the agent batch, networks, PPO/A2C and DDQN, and the
files of a run (checkpoints, curves, shipped policies)."""

# mujoco.mjx prints "Failed to import warp" when its optional backend is absent, and brax imports it;
# importing it quietly first, before any module of this stage imports brax, keeps the Python API silent.
import mjnav.sim._mjx  # noqa: E402, F401
