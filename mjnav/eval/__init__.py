"""Stage 4, eval: scripted policies, rollouts, outcome tables, the paper's tables, transfer studies,
rendering, plots and benchmarks."""

# mujoco.mjx prints "Failed to import warp" when its optional backend is absent, and brax imports it;
# importing it quietly first, before any module of this stage imports brax, keeps the Python API silent.
import mjnav.sim._mjx  # noqa: E402, F401
