"""Where the package data lives: shipped worlds, ROS maps, policies and the robot MJCF.

The data is inside the package (``mjnav/data``) so that an installed wheel has it; the repository's
top-level ``assets/`` and ``models/`` folders are links to the same files. Paths are resolved through
``importlib.resources`` so that they are also right for an installed (non-editable) package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DATA_DIR = Path(str(resources.files("mjnav") / "data"))
WORLDS_DIR = DATA_DIR / "worlds"
MAPS_DIR = DATA_DIR / "maps"
POLICIES_DIR = DATA_DIR / "policies"
ROBOT_XML = DATA_DIR / "models" / "kobuki.xml"
DEFAULT_POLICY = POLICIES_DIR / "default"

__all__ = ["DATA_DIR", "DEFAULT_POLICY", "MAPS_DIR", "POLICIES_DIR", "ROBOT_XML", "WORLDS_DIR"]
