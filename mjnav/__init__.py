"""mjnav: decentralized multi-robot lidar navigation on MuJoCo/MJX, trained end-to-end with deep RL.

Stages of the data flow, one sub-package each (imports point one way, left to right):
  worlds/ (world files, procedural worlds, ROS maps, grids) -> sim/ (robot, MjSpec scene, lidar,
  collisions, rewards, randomization, the batched MJX env) -> learn/ (configs, PPO/A2C/DDQN, run files)
  -> eval/ (rollouts, tables, videos, plots, benchmarks) -> cli/ (the ``mjnav`` command).
  ``export.py`` is the JAX-free numpy policy for a robot computer; ``paths.py`` locates package data.

The top-level names are loaded lazily so that a module without JAX needs (``mjnav.export``)
can be imported on a robot computer without JAX or MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "DISCRETE_ACTIONS": "mjnav.sim.env",
    "NavEnv": "mjnav.sim.env",
    "default_config": "mjnav.sim.env",
    "make_env": "mjnav.sim.env",
    "World": "mjnav.worlds.schema",
    "load": "mjnav.sim.registry",
    "get_world": "mjnav.worlds",
    "list_worlds": "mjnav.worlds",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mjnav' has no attribute {name!r}")
