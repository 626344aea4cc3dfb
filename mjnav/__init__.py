"""mjnav: decentralized multi-robot lidar navigation on MuJoCo/MJX, trained end-to-end with deep RL.

Stages of the data flow, one module each:
  world.py (world description) -> scene.py (MjSpec / MJCF) -> env.py (batched multi-agent MJX env,
  with lidar.py and collision.py) -> training -> checkpoints -> rollout.py (evaluation) / video.
"""

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent; that
# line would pollute every command's output (and JSON lines), so the import is made quietly here once.
with _contextlib.redirect_stdout(_io.StringIO()):
    import mujoco.mjx  # noqa: F401

from mjnav.env import DISCRETE_ACTIONS, NavEnv, default_config, make_env
from mjnav.world import World, get_world, list_worlds

__all__ = [
    "DISCRETE_ACTIONS",
    "NavEnv",
    "World",
    "default_config",
    "get_world",
    "list_worlds",
    "make_env",
]
__version__ = "0.1.0"
