"""Navigation metrics (issue 29 §4): clearances, near misses, jerk, path irregularity and TTC,
computed by hand for scripted episodes and checked through the compiled rollout."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.eval import nav_metrics as navm

DT, R = 0.25, 0.2
# One compilation per robot count instead of one per eager op.
STEP = jax.jit(navm.step_acc, static_argnames=("radius", "dt"))


def _episode(xy: np.ndarray, yaw: np.ndarray, cmd: np.ndarray, wall: np.ndarray, other=None):
    """Run the accumulators over one robot's scripted episode (``xy [T+1, 2]``, ``yaw [T+1]``,
    ``cmd [T, 2]``, wall clearance ``[T]``); ``other [T+1, 2]`` a second robot's path, or None."""
    n = 1 if other is None else 2
    acc = navm.init_acc((n,))
    T = len(cmd)
    for t in range(T):
        pts = [xy] if other is None else [xy, other]
        prev = np.stack([np.r_[p[t], yaw[t] if k == 0 else 0.0] for k, p in enumerate(pts)])
        end = np.stack([p[t + 1] for p in pts])
        acc = STEP(
            acc,
            prev_pose=jnp.asarray(prev, jnp.float32),
            end_xy=jnp.asarray(end, jnp.float32),
            yaw=jnp.asarray([yaw[t + 1]] + [0.0] * (n - 1), jnp.float32),
            continued=jnp.asarray([t < T - 1] * n),
            active=jnp.ones(n, bool),
            cmd=jnp.asarray([cmd[t]] + [[0.0, 0.0]] * (n - 1), jnp.float32),
            wall_clearance=jnp.asarray([wall[t]] * n, jnp.float32),
            radius=R,
            dt=DT,
        )
    travelled = np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum()
    out = navm.finish(jax.tree.map(lambda x: np.asarray(x)[:1], acc), np.array([travelled]))
    return {k: float(v[0]) for k, v in out.items()}


def test_straight_episode_zero_jerk_known_clearance():
    # 10 steps at 0.4 m/s along y = 1 beside a wall at y = 0: clearance 1 - R everywhere.
    T = 10
    xy = np.stack([0.1 * np.arange(T + 1), np.ones(T + 1)], -1)
    m = _episode(xy, np.zeros(T + 1), np.tile([0.4, 0.0], (T, 1)), np.full(T, 1.0 - R))
    assert m["min_clearance_world_m"] == pytest.approx(1.0 - R, abs=1e-6)
    assert m["jerk_lin"] == 0.0 and m["jerk_ang"] == 0.0
    assert m["irregularity_rad_per_m"] == 0.0 and m["near_miss_steps"] == 0.0
    assert math.isinf(m["min_clearance_robot_m"]) and math.isinf(m["min_ttc_s"])


def test_zigzag_episode_by_hand():
    # omega alternates +1, -1 rad/s (v 0.4 m/s): jerk |c_k - 2 c_{k-1} + c_{k-2}| / dt^2 = 4 / dt^2
    # for every k >= 2; the heading swings by 0.25 rad each step (one step not counted: the last).
    T = 8
    w = np.array([1.0 if k % 2 == 0 else -1.0 for k in range(T)])
    cmd = np.stack([np.full(T, 0.4), w], -1)
    yaw = np.concatenate([[0.0], np.cumsum(w * DT)])
    step = 0.1
    xy = np.zeros((T + 1, 2))
    for k in range(T):
        xy[k + 1] = xy[k] + step * np.array([math.cos(yaw[k]), math.sin(yaw[k])])
    wall = np.array([0.5, 0.4, 0.3, 0.05, 0.2, 0.08, 0.5, 0.5])
    m = _episode(xy, yaw, cmd, wall)
    assert m["jerk_lin"] == pytest.approx(0.0, abs=1e-5)
    assert m["jerk_ang"] == pytest.approx(4.0 / DT**2, rel=1e-5)  # 64 rad/s^3
    assert m["irregularity_rad_per_m"] == pytest.approx((T - 1) * 0.25 / (T * step), rel=1e-5)
    assert m["min_clearance_world_m"] == pytest.approx(0.05, abs=1e-6)
    assert m["near_miss_steps"] == 2.0  # 0.05 and 0.08 are under NEAR_MISS_M = 0.1


def test_robot_clearance_and_head_on_time_to_collision():
    # Two robots 3 m apart driving at each other at 0.4 m/s each: after one step they are 2.8 m
    # apart, closing at 0.8 m/s, and touch when 2R apart: TTC = (2.8 - 2R) / 0.8.
    T = 1
    a = np.array([[0.0, 0.0], [0.1, 0.0]])
    b = np.array([[3.0, 0.0], [2.9, 0.0]])
    m = _episode(a, np.zeros(T + 1), np.array([[0.4, 0.0]]), np.array([1.0]), other=b)
    assert m["min_clearance_robot_m"] == pytest.approx(2.8 - 2 * R, abs=1e-6)
    assert m["min_ttc_s"] == pytest.approx((2.8 - 2 * R) / 0.8, rel=1e-5)
    # Moving apart: never; overlapping: zero.
    t = navm.time_to_collision(
        jnp.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [5.3, 0.0]]),
        jnp.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
        jnp.ones(4, bool),
        R,
    )
    assert math.isinf(float(t[0])) and float(t[2]) == 0.0 and float(t[3]) == 0.0


def test_rollout_reports_the_metrics_per_episode(tiny_env):
    from mjnav.eval.evaluate import policy_from_arg
    from mjnav.eval.rollout import evaluate, nav_markdown_table

    # The program of test_evaluate's scripted rollout (one compilation for both in a suite run).
    r = evaluate(tiny_env, policy_from_arg("scripted", tiny_env), jax.random.PRNGKey(0), 2, 120)
    assert r.episodes > 0
    assert set(r.nav) == set(navm.NAV_COLUMNS)
    for k in navm.NAV_COLUMNS:
        assert r.nav[k].shape == (r.episodes,)
    wall = r.nav["min_clearance_world_m"]
    # A world collision ends with the disc touching an obstacle; other episodes stay clear.
    hit = r.outcome == 2
    assert (wall[hit] <= 1e-4).all() and (wall[~hit] > 0).all()
    robot = r.nav["min_clearance_robot_m"]
    assert (robot[r.outcome == 3] <= 1e-4).all()
    assert (r.nav["near_miss_steps"] >= 0).all() and (r.nav["min_ttc_s"] >= 0).all()
    d = json.loads(json.dumps(r.to_dict(episodes=True)))
    assert set(navm.NAV_COLUMNS) <= set(d["per_episode"]) and d["near_miss_m"] == navm.NEAR_MISS_M
    assert "min_clearance_world_m" in d["nav_metrics"]
    table = nav_markdown_table([("tiny", r)])
    assert "Min clearance, walls (m)" in table and "| tiny |" in table
    # Continuing a rollout in chunks keeps the metrics beside their episodes.
    kept = r.started_before(30)
    assert all(len(v) == kept.episodes for v in kept.nav.values())
