"""Each reward term of the paper (section 2.1, Table 2) against hand-computed cases."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.sim import reward as rw
from mjnav.sim.env import default_config

T2 = default_config().reward


def test_table2_defaults():
    assert (T2.goal, T2.c_world, T2.c_robot) == (1.0, 0.75, 1.0)
    assert (T2.d_pos, T2.d_neg, T2.a_pos, T2.a_neg) == (0.01, 0.002, 0.001, 0.0002)
    assert (T2.l_pos, T2.l_neg, T2.w_neg) == (0.05, 0.01, 0.01)


def test_distance_reward_positive_and_negative_scaling():
    r = rw.distance_reward(jnp.array([5.0, 5.0, 5.0]), jnp.array([4.8, 5.3, 5.0]), 0.01, 0.002)
    np.testing.assert_allclose(r, [0.2 * 0.01, -0.3 * 0.002, 0.0], rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize(
    "yaw, goal, expected",
    [
        (0.0, (2.0, 0.0), 1.0 * 0.001),  # facing the goal: alpha = 0, alpha_norm = 1
        (0.0, (0.0, 2.0), 0.0),  # 90 degrees: alpha_norm = 0
        (0.0, (-2.0, 0.0), -1.0 * 0.0002),  # facing away: alpha_norm = -1, scaled by a_neg
        (math.pi / 4, (1.0, 0.0), 0.5 * 0.001),  # 45 degrees: alpha_norm = 0.5
        (0.0, (-1.0, -1.0), -0.5 * 0.0002),  # 135 degrees: alpha_norm = -0.5
    ],
)
def test_orientation_reward(yaw, goal, expected):
    r = rw.orientation_reward(
        jnp.array([yaw]), jnp.zeros((1, 2)), jnp.array([goal]), T2.a_pos, T2.a_neg
    )
    np.testing.assert_allclose(r, [expected], atol=1e-8)


def test_shortest_distance_reward_only_below_best():
    r, best = rw.shortest_distance_reward(
        jnp.array([3.0, 3.0, 3.0]), jnp.array([2.5, 3.0, 3.4]), 0.05
    )
    np.testing.assert_allclose(r, [0.5 * 0.05, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(best, [2.5, 3.0, 3.0])


def test_min_laser_reward():
    # threshold = radius 0.176 + l_laser 0.3 = 0.476 m
    r = rw.min_laser_reward(jnp.array([0.276, 0.476, 2.0]), 0.176, 0.3, 0.01)
    np.testing.assert_allclose(r, [-0.2 * 0.01, 0.0, 0.0], atol=1e-8)


def test_wiggle_reward_counts_left_right_flips():
    T, n_max, w_dir, w_neg = 8, 2, 0.2, 0.01
    window = jnp.zeros((1, T))
    prev_w, prev_f = jnp.zeros(1), jnp.zeros(1, jnp.int32)
    rewards, fs = [], []
    # omega commands alternating hard left / hard right: every step after the first flips F.
    for w in [1.0, -1.0, 1.0, -1.0, 1.0, 1.0, 1.05]:
        r, f, window = rw.wiggle_reward(prev_w, jnp.array([w]), prev_f, window, w_dir, n_max, w_neg)
        rewards.append(float(r[0]))
        fs.append(int(f[0]))
        prev_w, prev_f = jnp.array([w]), f
    assert fs == [1, -1, 1, -1, 1, 0, 0]  # the last two changes are below the threshold: straight
    # Flips at steps 2, 3, 4, 5: the penalty starts once more than N = 2 flips are in the window.
    assert rewards[:3] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(rewards[3], -w_neg / T * 3, rtol=1e-6)
    np.testing.assert_allclose(rewards[4], -w_neg / T * 4, rtol=1e-6)
    np.testing.assert_allclose(rewards[6], -w_neg / T * 4, rtol=1e-6)


def test_wiggle_window_forgets_after_t_steps():
    window = jnp.array([[1.0, 1.0, 1.0]])
    r, _, window = rw.wiggle_reward(
        jnp.zeros(1), jnp.zeros(1), jnp.zeros(1, jnp.int32), window, 0.2, 2, 0.01
    )
    np.testing.assert_allclose(window, [[1.0, 1.0, 0.0]])
    assert float(r[0]) == 0.0  # two flips left in the window: not more than N
