"""The layout of one agent's observation, defined once for the env, the networks and the exporter.

An observation is ``frames`` stacked frames, oldest first, stored field-major and frame-minor::

    [lidar: frames*B | goal_dir: frames*2 | goal_dist: frames*1 | vel: frames*2]

and one frame (what the env computes each step, and what a robot computer builds from its sensors)
is ``[lidar: B | goal_dir: 2 | goal_dist: 1 | vel: 2]``, ``B + 5`` numbers. The units and meaning of
every entry are in ``docs/observation.md``.

This module is deliberately dependency-free (a dataclass of ints, slicing only): ``mjnav.export``
uses it on a robot computer that has neither JAX nor MuJoCo.
"""

from __future__ import annotations

import dataclasses
from typing import Any

# The fields of one frame and their widths, in storage order.
FIELDS: tuple[tuple[str, int], ...] = (("lidar", -1), ("goal_dir", 2), ("goal_dist", 1), ("vel", 2))
# Entries of one frame besides the lidar: goal_dir (2) + goal_dist (1) + vel (2).
NON_LIDAR_PER_FRAME = 5
# Stacked frames of the paper's observation (four frames at 0.25 s: one second of history).
DEFAULT_FRAMES = 4


@dataclasses.dataclass(frozen=True)
class ObsLayout:
    """Where each field of each frame sits in the flat observation vector.

    Attributes:
      num_beams: lidar beams per frame (``B``).
      frames: stacked frames (``F``), oldest first.
    """

    num_beams: int
    frames: int = DEFAULT_FRAMES

    def width(self, field: str) -> int:
        """Entries of ``field`` in one frame."""
        for name, w in FIELDS:
            if name == field:
                return self.num_beams if w < 0 else w
        raise KeyError(f"unknown observation field {field!r} (one of lidar, goal_dir, ...)")

    @property
    def frame_size(self) -> int:
        """Entries of one frame: ``num_beams + 5``."""
        return self.num_beams + NON_LIDAR_PER_FRAME

    @property
    def size(self) -> int:
        """Entries of the flat observation: ``frames * (num_beams + 5)``."""
        return self.frames * self.frame_size

    def frame_slice(self, field: str) -> slice:
        """The columns of ``field`` within one frame."""
        start = 0
        for name, _ in FIELDS:
            w = self.width(name)
            if name == field:
                return slice(start, start + w)
            start += w
        raise KeyError(field)

    def obs_slice(self, field: str) -> slice:
        """The entries of ``field`` (all frames) within the flat observation."""
        start = 0
        for name, _ in FIELDS:
            w = self.frames * self.width(name)
            if name == field:
                return slice(start, start + w)
            start += w
        raise KeyError(field)

    def split(self, obs: Any) -> dict[str, Any]:
        """``obs [..., size]`` -> each field's ``[..., frames * width]`` entries, by name."""
        return {name: obs[..., self.obs_slice(name)] for name, _ in FIELDS}

    def split_frames(self, obs: Any) -> dict[str, Any]:
        """``obs [N, size]`` -> each field as ``[N, frames, width]`` (oldest frame first)."""
        return {
            name: obs[:, self.obs_slice(name)].reshape(-1, self.frames, self.width(name))
            for name, _ in FIELDS
        }

    def split_frame(self, frame: Any) -> dict[str, Any]:
        """One frame ``[..., frame_size]`` -> each field's ``[..., width]`` entries, by name."""
        return {name: frame[..., self.frame_slice(name)] for name, _ in FIELDS}


__all__ = ["DEFAULT_FRAMES", "FIELDS", "NON_LIDAR_PER_FRAME", "ObsLayout"]
