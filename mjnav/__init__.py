"""mjnav: decentralized multi-robot lidar navigation on MuJoCo/MJX, trained end-to-end with deep RL.

Stages of the data flow, one module each:
  world.py (world description) -> scene.py (MjSpec / MJCF) -> env.py (batched multi-agent MJX env,
  with lidar.py and collision.py) -> training.py / ppo.py (trainer, checkpoints) -> rollout.py
  (evaluation) -> policy_export.py (JAX-free policy for a robot computer).

The top-level names are loaded lazily so that a module without JAX needs (``mjnav.policy_export``)
can be imported on a robot computer without JAX or MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "DISCRETE_ACTIONS": "mjnav.env",
    "NavEnv": "mjnav.env",
    "default_config": "mjnav.env",
    "make_env": "mjnav.env",
    "World": "mjnav.world",
    "get_world": "mjnav.world",
    "list_worlds": "mjnav.world",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mjnav' has no attribute {name!r}")
