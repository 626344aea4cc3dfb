"""The robot and its lidar: physical facts and the beam geometry shared by every stage."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjnav.errors import ConfigError
from mjnav.paths import ROBOT_XML  # noqa: F401  (re-exported: the Kobuki MJCF in the package data)

# Kobuki facts (datasheet); the MJCF in models/kobuki.xml is built with the same numbers.
KOBUKI_RADIUS = 0.176
KOBUKI_WHEEL_RADIUS = 0.035
KOBUKI_WHEEL_SEPARATION = 0.230
KOBUKI_MASS = 2.35
# Height of the lidar plane above the floor: inside the cylindrical part of the hull capsule
# (z in [0.186, 0.314]) and below the walls (0.5 m).
LIDAR_HEIGHT = 0.25


@dataclasses.dataclass(frozen=True)
class LidarSpec:
    """A planar scanning lidar (defaults: Hokuyo UST-20LX).

    Attributes:
      num_beams: beams per scan; 270 degrees at 0.25 degrees is 1081 beams (both ends included).
      fov_deg: field of view, centred on the robot's heading.
      range_min, range_max: valid range (m); range_max is also the rangefinder cutoff.
      noise: amplitude of the additive uniform noise in metres (the paper's +-0.04 m); 0 disables it.
    """

    num_beams: int = 1081
    fov_deg: float = 270.0
    range_min: float = 0.06
    range_max: float = 20.0
    noise: float = 0.04

    def __post_init__(self) -> None:
        if not isinstance(self.num_beams, int) or self.num_beams < 1:
            raise ConfigError(
                "lidar.num_beams", f"must be a positive integer, got {self.num_beams!r}"
            )
        if not 0 < self.fov_deg <= 360:
            raise ConfigError("lidar.fov_deg", f"must be in (0, 360], got {self.fov_deg!r}")
        if not 0 <= self.range_min < self.range_max:
            raise ConfigError(
                "lidar.range_min",
                f"need 0 <= range_min < range_max, got {self.range_min!r} and {self.range_max!r}",
            )
        if self.noise < 0:
            raise ConfigError("lidar.noise", f"must not be negative, got {self.noise!r}")

    def beam_angles(self) -> np.ndarray:
        """Beam directions in the robot frame (rad), from right (-fov/2) to left (+fov/2)."""
        fov = math.radians(self.fov_deg)
        if self.num_beams == 1:
            return np.zeros(1)
        if self.fov_deg >= 360:
            # A full circle must not measure the same direction twice.
            return -math.pi + np.arange(self.num_beams) * (2 * math.pi / self.num_beams)
        return np.linspace(-fov / 2, fov / 2, self.num_beams)
