"""``mujoco.mjx``, imported quietly.

mujoco.mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent; that line
would pollute every command's output (and JSON lines), so every mjnav module takes ``mjx`` from here.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

__all__ = ["mjx"]
