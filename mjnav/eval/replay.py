"""Interactive replays: evaluation rollouts recorded into one self-contained HTML file.

:func:`record_replay` runs the one rollout engine (:func:`mjnav.eval.rollout.evaluate_episodes`) with a
``trace`` (:func:`replay_trace`) that records, after the reset and after every step, every robot's pose,
its observation summary (goal bearing and distance, measured v and omega of the newest frame), its goal,
its outcome and where a finished episode ended, plus the lidar ranges of one chosen robot. On the host,
:func:`build_replay` turns that trace and the rollout's finished episodes into a :class:`Replay`: the
world's geometry, per-agent-episode rows (outcome, time to goal, path ratio, start and end frames) and the
reference path of each episode (:func:`mjnav.eval.rollout.reference_paths`: any-angle, the very path
whose length the rollout's shortest is).

:func:`encode_replay` quantizes it into a JSON document of base64 little-endian integer arrays
(positions as int16 centimetres, angles as int16 fractions of pi, ranges as uint16 centimetres) and
:func:`replay_html` puts that document into the page template ``replay_template.html`` (package data;
plain JavaScript and a canvas, no network). :func:`decode_replay` is the inverse of the encoding and
:func:`read_replay` reads a written file back. Sizes: 16 robots x 500 steps x 8 worlds with one robot's
1081-beam scans measured 2.71 MB (docs/replay.md).
"""

from __future__ import annotations

import base64
import dataclasses
import importlib.resources
import json
import math
import re
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mjnav.errors import MjnavError, plural
from mjnav.eval.nav_metrics import NAV_COLUMNS
from mjnav.eval.progress import Emit
from mjnav.eval.rollout import EvalResult, Policy, Trace, evaluate_episodes
from mjnav.sim.env import NavEnv
from mjnav.worlds.schema import World

REPLAY_FORMAT = "mjnav-replay/1"
REPLAY_SUFFIXES = (".html", ".htm")
TEMPLATE = "replay_template.html"
# The template's one placeholder, inside <script type="application/json" id="replay-data">.
PLACEHOLDER = "__MJNAV_REPLAY_DATA__"

# Quantization: positions in POS_UNIT metres (int16: +-327 m), angles in pi / ANGLE_SCALE rad (int16),
# distances and ranges in centimetres (uint16: 655 m), speeds in mm/s and mrad/s (int16).
POS_UNIT = 0.01
ANGLE_SCALE = 32767
PARKED = -32768  # a parked agent (no free start node, waiting off the map) has no position
_INT16 = (-32767, 32767)


# --------------------------------------------------------------------------------------------------
# The decoded replay


@dataclasses.dataclass
class Replay:
    """Everything a replay file shows, in SI units (what :func:`decode_replay` returns).

    Frames are ``steps + 1``: frame 0 is the state after the reset, frame ``t`` the state after step
    ``t``. ``W`` world instances, ``A`` robots, ``B`` lidar beams, ``F`` frames.

    Attributes:
      meta: scalars: ``world``, ``policy``, ``num_agents``, ``num_worlds``, ``steps``, ``ctrl_dt``,
        ``max_steps``, ``robot_radius``, ``goal_tolerance``, ``range_max``, ``rays_world`` and
        ``rays_robot`` (``None`` without rays), ``seed``, ``counts`` (finished episodes per outcome).
      world: the arena: ``width``, ``height``, ``boxes`` (rows cx, cy, hx, hy, yaw), ``circles``
        (cx, cy, r), ``pairing``, ``starts`` and ``goals`` (node lists; ``goals`` empty for random
        pairing) and ``start_group`` / ``goal_group`` (group index per node).
      colors: ``[A, 3]`` robot colours, RGB in [0, 1].
      pose: ``[F, W, A, 3]`` x, y (m) and yaw (rad); NaN where an agent is parked.
      obs: ``[F, W, A, 4]`` the newest observation frame: goal bearing (rad, robot frame), goal
        distance (m), measured v (m/s) and omega (rad/s).
      beams: ``[B]`` beam angles (rad, robot frame).
      rays: ``[F, B]`` ranges (m) of robot ``rays_robot`` of world ``rays_world``, or None.
      episodes: one row per agent-episode, columns of equal length: ``world``, ``agent``,
        ``start_frame``, ``end_frame``, ``outcome`` (0: still running at the last frame),
        ``start``, ``goal``, ``end`` (``[n, 2]``), ``duration`` (s), ``travelled`` (m), ``shortest``
        (m, the reference path less the goal tolerance; ``inf`` unknown), ``path`` (index into
        ``paths``, -1 none).
      paths: the reference polylines ``[k, 2]`` (m) the episodes refer to.
    """

    meta: dict[str, Any]
    world: dict[str, Any]
    colors: np.ndarray
    pose: np.ndarray
    obs: np.ndarray
    beams: np.ndarray
    rays: np.ndarray | None
    episodes: dict[str, np.ndarray]
    paths: list[np.ndarray]

    @property
    def frames(self) -> int:
        """Frames recorded (``steps + 1``)."""
        return int(self.pose.shape[0])


EPISODE_COLUMNS = (
    "world",
    "agent",
    "start_frame",
    "end_frame",
    "outcome",
    "start",
    "goal",
    "end",
    "duration",
    "travelled",
    "shortest",
    "path",
    *NAV_COLUMNS,
)
# Columns of floats (NaN unknown), the rest ints or points.
_FLOAT_COLUMNS = ("duration", "travelled", "shortest", *NAV_COLUMNS)


# --------------------------------------------------------------------------------------------------
# Recording


def replay_trace(env: NavEnv, rays: tuple[int, int] | None) -> Trace:
    """The ``trace`` of :func:`mjnav.eval.rollout.evaluate_episodes` a replay needs.

    Args:
      env: the environment.
      rays: ``(world, robot)`` whose lidar ranges are recorded, or None for none.
    """
    from mjnav.eval.policies import last_frame

    def trace(state: Any) -> dict[str, jax.Array]:
        info = state.info
        ranges, goal_dir, dist, vel = jax.vmap(lambda o: last_frame(env, o))(state.obs)
        out = {
            "pose": jax.vmap(env.poses)(state.pipeline_state),
            "outcome": info["outcome"],
            "end_xy": info["end_xy"],
            "goal": info["goal"],
            "parked": info["parked"],
            "goal_dir": goal_dir,
            "goal_dist": dist,
            "vel": vel,
        }
        if rays is not None:
            out["rays"] = ranges[rays[0], rays[1]]
        return out

    return trace


def bag_trace(env: NavEnv, rays: tuple[int, int] | None = None) -> Trace:
    """:func:`replay_trace` plus every robot's newest scan ``lidar [W, A, B]`` (what a bag needs;
    :func:`mjnav.interop.rosbag.write_bag` writes)."""
    from mjnav.eval.policies import last_frame

    base = replay_trace(env, rays)

    def trace(state: Any) -> dict[str, jax.Array]:
        out = base(state)
        out["lidar"] = jax.vmap(lambda o: last_frame(env, o)[0])(state.obs)
        return out

    return trace


def check_rays(rays: tuple[int, int] | None, num_worlds: int, num_agents: int) -> None:
    """MjnavError unless ``rays = (world, robot)`` names a recorded robot; cheap, checked first."""
    if rays is None:
        return
    w, a = rays
    if not 0 <= w < num_worlds:
        raise MjnavError(f"--rays-world {w}: world {w} does not exist (recording {num_worlds})")
    if not 0 <= a < num_agents:
        raise MjnavError(
            f"--rays {a}: robot {a} does not exist (the world has {num_agents} robots)"
        )


def record_replay(
    env: NavEnv,
    policy: Policy,
    rng: jax.Array,
    num_worlds: int,
    num_steps: int,
    *,
    rays: tuple[int, int] | None = (0, 0),
    policy_name: str = "",
    seed: int | None = None,
    progress: Emit | None = None,
    bag: bool = False,
) -> tuple[EvalResult, Replay]:
    """Roll ``policy`` out in ``num_worlds`` worlds for ``num_steps`` steps and record a replay.

    Args:
      env: the environment.
      policy: ``(obs [A, D], rng) -> action``.
      rng: the rollout's key (as :func:`mjnav.eval.rollout.evaluate_episodes` takes it).
      num_worlds: parallel world instances.
      num_steps: control steps (one compiled chunk).
      rays: ``(world, robot)`` whose scans are recorded, or None.
      policy_name: shown in the page.
      seed: shown in the page.
      progress: progress lines.
      bag: also record every robot's scans, for :func:`mjnav.interop.rosbag.write_bag`.

    Returns:
      The evaluation result (every finished agent-episode) and the replay.
    """
    check_rays(rays, num_worlds, env.num_agents)
    if num_steps < 1:
        raise MjnavError(f"steps must be positive, got {num_steps}")
    result = evaluate_episodes(
        env,
        policy,
        rng,
        num_worlds,
        None,
        replay_chunk(num_steps),
        progress=progress,
        trace=bag_trace(env, rays) if bag else replay_trace(env, rays),
        total_steps=num_steps,
    )
    if progress is not None:
        progress(f"building the page: {plural(result.episodes, 'finished agent-episode')}")
    return result, build_replay(env, result, rays=rays, policy_name=policy_name, seed=seed)


def replay_chunk(num_steps: int, most: int = 100) -> int:
    """Steps per compiled chunk of a recording: the largest divisor of ``num_steps`` up to
    ``most`` (the recording has exactly ``num_steps`` steps, and a progress line per chunk);
    ``num_steps`` itself, one chunk, when its divisors are all below 20 (too many short chunks)."""
    if num_steps <= most:
        return num_steps
    best = max(d for d in range(1, most + 1) if num_steps % d == 0)
    return best if best >= 20 else num_steps


# Pages up to this size open and scrub smoothly in a browser (what --steps is checked against).
PAGE_BUDGET_BYTES = 5_000_000


def page_bytes(num_worlds: int, num_agents: int, steps: int, beams: int | None) -> int:
    """About how large a replay page of this size is (bytes; within a few % of written pages).

    Per frame and robot: x, y, yaw (int16 each) and the observation summary (4 x 16 bit); per
    frame the recorded robot's ``beams`` ranges (uint16; ``None``: no rays); base64 makes 4 bytes
    of 3; plus the page template.
    """
    frames = steps + 1
    raw = frames * num_worlds * num_agents * 14 + frames * 2 * (beams or 0)
    return int(raw * 4 / 3) + len(template().encode())


def steps_that_fit(
    num_worlds: int, num_agents: int, beams: int | None, budget: int = PAGE_BUDGET_BYTES
) -> int:
    """The most steps whose page stays within ``budget`` bytes (:func:`page_bytes`)."""
    per_frame = page_bytes(num_worlds, num_agents, 1, beams) - page_bytes(
        num_worlds, num_agents, 0, beams
    )
    return max(0, (budget - page_bytes(num_worlds, num_agents, 0, beams)) // per_frame)


def page_size_note(num_worlds: int, num_agents: int, steps: int, beams: int | None) -> str | None:
    """What to say before a recording whose page would pass :data:`PAGE_BUDGET_BYTES`, or None."""
    size = page_bytes(num_worlds, num_agents, steps, beams)
    if size <= PAGE_BUDGET_BYTES:
        return None
    fit = steps_that_fit(num_worlds, num_agents, beams)
    rays = " or --no-rays" if beams else ""
    return (
        f"note: {plural(steps, 'step')} of {plural(num_worlds, 'world')} x "
        f"{plural(num_agents, 'robot')} make a page of about {size / 1e6:.1f} MB, past the "
        f"{PAGE_BUDGET_BYTES / 1e6:.0f} MB a browser replays smoothly; --steps {fit} fits "
        f"(or a smaller --num-worlds{rays}). Recording all {steps} anyway."
    )


def _world_dict(world: World) -> dict[str, Any]:
    """The arena as plain lists (what the page draws)."""

    def rows(a: np.ndarray) -> list[list[float]]:
        return [[round(float(v), 5) for v in r] for r in np.asarray(a).tolist()]

    if world.pairing == "random":
        starts, goals = np.asarray(world.nodes).reshape(-1, 2), np.zeros((0, 2))
        start_group: list[int] = [0] * len(starts)
        goal_group: list[int] = []
    else:
        starts = np.concatenate([np.asarray(g.starts).reshape(-1, 2) for g in world.groups])
        goals = np.concatenate([np.asarray(g.goals).reshape(-1, 2) for g in world.groups])
        start_group = [k for k, g in enumerate(world.groups) for _ in g.starts]
        goal_group = [k for k, g in enumerate(world.groups) for _ in g.goals]
    return {
        "name": world.name,
        "width": float(world.width),
        "height": float(world.height),
        "boxes": rows(world.box_array()),
        "circles": rows(world.circle_array()),
        "pairing": world.pairing,
        "starts": rows(starts),
        "goals": rows(goals),
        "start_group": start_group,
        "goal_group": goal_group,
    }


def astar_paths(
    world: World, starts: np.ndarray, goals: np.ndarray, radius: float, resolution: float = 0.1
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The reference path of every ``(start, goal)`` pair: the one the rollout's shortest is.

    :func:`mjnav.eval.rollout.reference_paths` (A* on the grid, string-pulled by line of sight), so
    the page draws the path whose length the table's ``shortest`` is. Equal pairs share one path.

    Returns:
      ``(index [n], paths)``: ``paths[index[i]]`` is pair ``i``'s polyline, ``index[i] = -1`` none.
    """
    from mjnav.eval.rollout import reference_paths

    starts = np.asarray(starts, np.float64).reshape(-1, 2)
    goals = np.asarray(goals, np.float64).reshape(-1, 2)
    index = np.full(len(starts), -1, np.int32)
    paths: list[np.ndarray] = []
    seen: dict[tuple[float, ...], int] = {}
    keys = [(*np.round(s, 3), *np.round(g, 3)) for s, g in zip(starts, goals, strict=True)]
    first = {k: i for i, k in reversed(list(enumerate(keys)))}
    order = sorted(first.values())
    planned = reference_paths(world, starts[order], goals[order], radius, resolution)
    for i, path in zip(order, planned, strict=True):
        seen[keys[i]] = -1 if path is None else len(paths)
        if path is not None:
            paths.append(path)
    for i, k in enumerate(keys):
        index[i] = seen[k]
    return index, paths


def build_replay(
    env: NavEnv,
    result: EvalResult,
    *,
    rays: tuple[int, int] | None,
    policy_name: str = "",
    seed: int | None = None,
) -> Replay:
    """A :class:`Replay` from a result of :func:`evaluate_episodes` run with :func:`replay_trace`.

    The rollout's finished episodes are in the order of its records (step, world, agent); the trace's
    outcomes give the same order, which attaches each episode's world, agent and frames to it.
    """
    from mjnav.sim.scene import robot_color

    tr = result.trace
    if tr is None:
        raise MjnavError("the result carries no trace: run evaluate_episodes with replay_trace")
    F, W, A = np.asarray(tr["outcome"]).shape
    pose, obs = _poses_and_obs(tr)
    rows = _finished_rows(tr, result)
    rows += _running_rows(env, tr, pose, rows)
    rows.sort(key=lambda r: (r["world"], r["agent"], r["start_frame"]))
    index, paths = _reference_of_rows(env, rows)
    return Replay(
        meta=_replay_meta(env, result, rays, policy_name, seed, F - 1, W),
        world=_world_dict(env.world),
        colors=np.asarray([robot_color(i, A)[:3] for i in range(A)], np.float64),
        pose=pose,
        obs=obs,
        beams=np.asarray(env.lidar.beam_angles(), np.float64),
        rays=None if rays is None else np.asarray(tr["rays"], np.float64),
        episodes=_episode_columns(rows, index),
        paths=paths,
    )


def _poses_and_obs(tr: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``pose [F, W, A, 3]`` (NaN where parked) and the observation summary ``[F, W, A, 4]``."""
    parked = np.asarray(tr["parked"], bool)
    pose = np.asarray(tr["pose"], np.float64).copy()
    pose[parked] = np.nan
    bearing = np.arctan2(tr["goal_dir"][..., 1], tr["goal_dir"][..., 0])
    obs = np.stack([bearing, tr["goal_dist"], tr["vel"][..., 0], tr["vel"][..., 1]], -1)
    return pose, obs


def _finished_rows(tr: dict[str, Any], result: EvalResult) -> list[dict[str, Any]]:
    """One row per finished episode of ``result``, with its world, agent and frames."""
    outcome = np.asarray(tr["outcome"])
    _, W, A = outcome.shape
    ended = np.argwhere(outcome[1:] > 0)  # (t - 1, w, a), in the rollout's record order
    if len(ended) != result.episodes:
        raise MjnavError(f"trace has {len(ended)} finished episodes, the result {result.episodes}")
    rows: list[dict[str, Any]] = []
    last_end = np.zeros((W, A), np.int64)
    for k, (t1, w, a) in enumerate(ended):
        t = int(t1) + 1
        rows.append(
            {
                "world": w,
                "agent": a,
                "start_frame": int(last_end[w, a]),
                "end_frame": t,
                "outcome": int(outcome[t, w, a]),
                "start": result.start[k],
                "goal": result.goal[k],
                "end": np.asarray(tr["end_xy"][t, w, a], np.float64),
                "duration": float(result.duration[k]),
                "travelled": float(result.travelled[k]),
                "shortest": float(result.shortest[k]),
                **{
                    c: float(result.nav[c][k]) if c in result.nav else math.nan for c in NAV_COLUMNS
                },
            }
        )
        last_end[w, a] = t
    return rows


def _running_rows(
    env: NavEnv, tr: dict[str, Any], pose: np.ndarray, finished: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The episodes still running at the last frame (censored: not in the result's statistics)."""
    F, W, A = np.asarray(tr["outcome"]).shape
    parked = np.asarray(tr["parked"], bool)
    last_end = np.zeros((W, A), np.int64)
    for r in finished:
        last_end[r["world"], r["agent"]] = max(last_end[r["world"], r["agent"]], r["end_frame"])
    rows: list[dict[str, Any]] = []
    for w in range(W):
        for a in range(A):
            s = int(last_end[w, a])
            # A parked agent (no free start node) begins its episode where it reappears.
            free = np.nonzero(~parked[s:, w, a])[0]
            if len(free) == 0:
                continue
            s += int(free[0])
            travelled = np.nansum(np.linalg.norm(np.diff(pose[s:, w, a, :2], axis=0), axis=-1))
            rows.append(
                {
                    "world": w,
                    "agent": a,
                    "start_frame": s,
                    "end_frame": F - 1,
                    "outcome": 0,
                    "start": pose[s, w, a, :2],
                    "goal": np.asarray(tr["goal"][F - 1, w, a], np.float64),
                    "end": pose[F - 1, w, a, :2],
                    "duration": (F - 1 - s) * float(env.config.ctrl_dt),
                    "travelled": float(travelled),
                    "shortest": math.nan,
                    **dict.fromkeys(NAV_COLUMNS, math.nan),  # measured when an episode ends
                }
            )
    return rows


def _reference_of_rows(
    env: NavEnv, rows: list[dict[str, Any]]
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Each row's reference path (index into the paths); running rows get their shortest here."""
    from mjnav.eval.rollout import shortest_paths

    radius = float(env.config.robot.radius)
    tol = float(env.config.goal_tolerance)
    starts = np.asarray([r["start"] for r in rows], np.float64).reshape(-1, 2)
    goals = np.asarray([r["goal"] for r in rows], np.float64).reshape(-1, 2)
    index, paths = astar_paths(env.world, starts, goals, radius)
    running = np.asarray([r["outcome"] == 0 for r in rows], bool)
    if running.any():
        sp = shortest_paths(env.world, starts[running], goals[running], radius)
        for r, v in zip([r for r in rows if r["outcome"] == 0], sp, strict=True):
            r["shortest"] = max(float(v) - tol, 0.0)
    return index, paths


def _episode_columns(rows: list[dict[str, Any]], index: np.ndarray) -> dict[str, np.ndarray]:
    """The rows as the columns of :attr:`Replay.episodes`."""
    episodes: dict[str, np.ndarray] = {}
    for col in EPISODE_COLUMNS:
        if col == "path":
            episodes[col] = index.astype(np.int32)
        elif col in ("start", "goal", "end"):
            episodes[col] = np.asarray([r[col] for r in rows], np.float64).reshape(-1, 2)
        elif col in _FLOAT_COLUMNS:
            episodes[col] = np.asarray([r[col] for r in rows], np.float64)
        else:
            episodes[col] = np.asarray([r[col] for r in rows], np.int32)
    return episodes


def _replay_meta(
    env: NavEnv,
    result: EvalResult,
    rays: tuple[int, int] | None,
    policy_name: str,
    seed: int | None,
    steps: int,
    num_worlds: int,
) -> dict[str, Any]:
    """The scalars of :attr:`Replay.meta`."""
    return {
        "format": REPLAY_FORMAT,
        "world": env.world.name,
        "policy": policy_name,
        "num_agents": env.num_agents,
        "num_worlds": num_worlds,
        "steps": steps,
        "ctrl_dt": float(env.config.ctrl_dt),
        "max_steps": int(env.config.max_steps),
        "robot_radius": float(env.config.robot.radius),
        "goal_tolerance": float(env.config.goal_tolerance),
        "range_max": float(env.lidar.range_max),
        "rays_world": None if rays is None else int(rays[0]),
        "rays_robot": None if rays is None else int(rays[1]),
        "seed": seed,
        "counts": result.counts(),
    }


# --------------------------------------------------------------------------------------------------
# Encoding


def _pack(a: np.ndarray, dtype: str) -> dict[str, Any]:
    """An integer array as ``{"dtype", "shape", "b64"}`` (little endian, C order)."""
    arr = np.ascontiguousarray(a, np.dtype(dtype).newbyteorder("<"))
    return {
        "dtype": dtype,
        "shape": list(arr.shape),
        "b64": base64.b64encode(arr.tobytes()).decode("ascii"),
    }


def _unpack(d: dict[str, Any]) -> np.ndarray:
    dt = np.dtype(d["dtype"]).newbyteorder("<")
    return (
        np.frombuffer(base64.b64decode(d["b64"]), dt)
        .reshape(d["shape"])
        .astype(dt.newbyteorder("="))
    )


def _q(x: np.ndarray, scale: float, lo: int = _INT16[0], hi: int = _INT16[1]) -> np.ndarray:
    """Round ``x * scale`` into ``[lo, hi]`` (NaN -> lo)."""
    y = np.round(np.nan_to_num(np.asarray(x, np.float64) * scale, nan=lo))
    return np.clip(y, lo, hi)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle, np.float64) + np.pi) % (2 * np.pi) - np.pi


def _num(x: float, digits: int = 3) -> float | None:
    return None if not math.isfinite(x) else round(float(x), digits)


def encode_replay(replay: Replay) -> dict[str, Any]:
    """The JSON document of a replay: quantized arrays as base64 (see the module's docstring)."""
    pose = replay.pose
    parked = np.isnan(pose[..., 0])
    xy = _q(pose[..., :2], 1 / POS_UNIT)
    xy[parked] = PARKED
    yaw = _q(_wrap(pose[..., 2]) / np.pi, ANGLE_SCALE)
    obs = replay.obs
    ep = replay.episodes
    doc: dict[str, Any] = {
        "meta": dict(replay.meta, pos_unit=POS_UNIT, angle_scale=ANGLE_SCALE, parked=PARKED),
        "world": replay.world,
        "colors": [[round(float(c), 4) for c in rgb] for rgb in replay.colors],
        "xy": _pack(xy, "i2"),
        "yaw": _pack(yaw, "i2"),
        # Bearing as a fraction of pi, distance in cm, v in mm/s, omega in mrad/s.
        "obs": {
            "bearing": _pack(_q(_wrap(obs[..., 0]) / np.pi, ANGLE_SCALE), "i2"),
            "dist": _pack(_q(obs[..., 1], 100.0, 0, 65535), "u2"),
            "v": _pack(_q(obs[..., 2], 1000.0), "i2"),
            "w": _pack(_q(obs[..., 3], 1000.0), "i2"),
        },
        "beams": [round(float(b), 6) for b in replay.beams],
        "rays": None if replay.rays is None else _pack(_q(replay.rays, 100.0, 0, 65535), "u2"),
        "episodes": {
            **{
                k: [int(v) for v in ep[k]]
                for k in ("world", "agent", "start_frame", "end_frame", "outcome", "path")
            },
            **{k: _pack(_q(ep[k], 1 / POS_UNIT), "i2") for k in ("start", "goal", "end")},
            # A replay built without the navigation metrics has none (null, shown as a dash).
            **{
                k: [_num(v) for v in ep.get(k, np.full(len(ep["outcome"]), np.nan))]
                for k in _FLOAT_COLUMNS
            },
        },
        "paths": [_q(p, 1 / POS_UNIT).astype(int).ravel().tolist() for p in replay.paths],
    }
    return doc


def decode_replay(doc: dict[str, Any]) -> Replay:
    """The :class:`Replay` of a document of :func:`encode_replay` (quantized values)."""
    meta = dict(doc["meta"])
    if meta.get("format") != REPLAY_FORMAT:
        raise MjnavError(f"not a replay of format {REPLAY_FORMAT}: {meta.get('format')!r}")
    unit = float(meta.pop("pos_unit"))
    scale = float(meta.pop("angle_scale"))
    parked_code = int(meta.pop("parked"))
    xy_q = _unpack(doc["xy"])
    parked = xy_q[..., 0] == parked_code
    xy = xy_q.astype(np.float64) * unit
    xy[parked] = np.nan
    yaw = _unpack(doc["yaw"]).astype(np.float64) * (np.pi / scale)
    yaw[parked] = np.nan
    o = doc["obs"]
    obs = np.stack(
        [
            _unpack(o["bearing"]) * (np.pi / scale),
            _unpack(o["dist"]) / 100.0,
            _unpack(o["v"]) / 1000.0,
            _unpack(o["w"]) / 1000.0,
        ],
        -1,
    )
    e = doc["episodes"]
    episodes: dict[str, np.ndarray] = {}
    for k in EPISODE_COLUMNS:
        if k in ("start", "goal", "end"):
            episodes[k] = _unpack(e[k]).astype(np.float64).reshape(-1, 2) * unit
        elif k in _FLOAT_COLUMNS:  # pages written before the navigation metrics lack them
            values = e.get(k, [None] * len(e["outcome"]))
            episodes[k] = np.asarray([np.nan if v is None else v for v in values], np.float64)
        else:
            episodes[k] = np.asarray(e[k], np.int32)
    return Replay(
        meta=meta,
        world=doc["world"],
        colors=np.asarray(doc["colors"], np.float64),
        pose=np.concatenate([xy, yaw[..., None]], -1),
        obs=obs,
        beams=np.asarray(doc["beams"], np.float64),
        rays=None if doc["rays"] is None else _unpack(doc["rays"]) / 100.0,
        episodes=episodes,
        paths=[np.asarray(p, np.float64).reshape(-1, 2) * unit for p in doc["paths"]],
    )


# --------------------------------------------------------------------------------------------------
# The page


def template() -> str:
    """The page template (package data ``mjnav/eval/replay_template.html``)."""
    return importlib.resources.files("mjnav.eval").joinpath(TEMPLATE).read_text(encoding="utf-8")


def replay_html(replay: Replay) -> str:
    """The self-contained HTML page of ``replay``."""
    page = template()
    if page.count(PLACEHOLDER) != 1:
        raise MjnavError(f"{TEMPLATE}: expected one {PLACEHOLDER} placeholder")
    # `<` escaped: the document sits in a <script> element, where `</script>` would end it.
    text = json.dumps(encode_replay(replay), separators=(",", ":"), allow_nan=False)
    return page.replace(PLACEHOLDER, text.replace("<", "\\u003c"))


def write_replay(path: str | Path, replay: Replay) -> Path:
    """Write the page of ``replay`` to ``path`` (atomically); returns the path."""
    from mjnav.files import atomic_write

    out = Path(path)
    atomic_write(out, replay_html(replay).encode("utf-8"))
    return out


_DATA_RE = re.compile(r'<script type="application/json" id="replay-data">(.*?)</script>', re.DOTALL)


def read_replay(path: str | Path) -> Replay:
    """The replay in a page written by :func:`write_replay`."""
    text = Path(path).read_text(encoding="utf-8")
    m = _DATA_RE.search(text)
    if m is None:
        raise MjnavError(f"{path}: no replay data in this file")
    return decode_replay(json.loads(m.group(1)))


def replay_summary(path: str | Path, replay: Replay) -> str:
    """One line about a written replay: what it holds and its size."""
    size = Path(path).stat().st_size
    m = replay.meta
    rays = (
        f", rays of robot {m['rays_robot']} in world {m['rays_world']}"
        if m["rays_robot"] is not None
        else ""
    )
    return (
        f"wrote {path} ({size / 1e6:.2f} MB: {m['num_worlds']} world(s) x {m['num_agents']} robots x "
        f"{m['steps']} steps, {len(replay.episodes['outcome'])} agent-episodes{rays})"
    )


__all__ = [
    "PLACEHOLDER",
    "REPLAY_FORMAT",
    "REPLAY_SUFFIXES",
    "PAGE_BUDGET_BYTES",
    "Replay",
    "astar_paths",
    "build_replay",
    "check_rays",
    "decode_replay",
    "encode_replay",
    "page_bytes",
    "page_size_note",
    "read_replay",
    "record_replay",
    "replay_chunk",
    "replay_html",
    "replay_summary",
    "bag_trace",
    "replay_trace",
    "steps_that_fit",
    "template",
    "write_replay",
]
