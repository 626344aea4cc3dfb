"""PettingZoo adapter: PettingZoo's own API test, the episode mapping, names, errors, rendering."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
import warnings
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test  # noqa: E402

from mjnav.errors import MjnavError  # noqa: E402
from mjnav.interop.pettingzoo import MjnavParallelEnv  # noqa: E402
from mjnav.worlds.schema import World  # noqa: E402

MAX_STEPS = 12
BEAMS = 16


@pytest.fixture(scope="module")
def env(small_world: World) -> MjnavParallelEnv:
    # Two worlds of two robots: the batched naming and the vmapped step are under test too (two
    # robots, not more: NavEnv unrolls its restart placement per agent, and compiles take longer).
    e = MjnavParallelEnv(
        small_world,
        2,
        num_worlds=2,
        render_mode="rgb_array",
        config_overrides={"lidar.num_beams": BEAMS, "max_steps": MAX_STEPS},
        width=96,
        height=64,
    )
    yield e
    e.close()


def _random(env: MjnavParallelEnv) -> dict[str, Any]:
    return {a: env.action_space(a).sample() for a in env.agents}


def test_pettingzoo_parallel_api_test(env: MjnavParallelEnv) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=4 * MAX_STEPS)
    # The API test reports soft failures (an agent given a value after it finished, a live agent
    # missing from a dict) as warnings, not assertions.
    theirs = [str(w.message) for w in caught if "pettingzoo" in str(w.filename)]
    assert not theirs, theirs


def test_names_spaces_and_seeding(env: MjnavParallelEnv) -> None:
    assert env.possible_agents == [f"robot_{k}" for k in range(4)]
    obs, infos = env.reset(seed=3)
    assert env.agents == env.possible_agents
    assert infos["robot_3"] == {"world": 1, "robot": 1}
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
    assert env.action_space("robot_0").shape == (2,)
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["robot_3"], again["robot_3"])
    other, _ = env.reset(seed=4)
    assert not np.array_equal(obs["robot_3"], other["robot_3"])


def test_finished_agents_leave_with_the_right_flag(env: MjnavParallelEnv) -> None:
    env.reset(seed=11)
    A = env.robots_per_world
    seen: dict[str, str] = {}
    steps = 0
    while env.agents:
        live = list(env.agents)
        obs, rew, term, trunc, infos = env.step(_random(env))
        steps += 1
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(infos) == set(live)
        for a in live:
            outcome = infos[a]["outcome"]
            if outcome in ("goal", "collision_world", "collision_robot"):
                assert term[a] and not trunc[a]
            elif outcome == "timeout":
                assert trunc[a] and not term[a]
            else:
                assert outcome == "running" and not (term[a] or trunc[a])
                assert a in env.agents
            if term[a] or trunc[a]:
                seen[a] = outcome
                assert a not in env.agents
        # Every finished robot is out of the world: far outside the arena, where no lidar reaches.
        xy = env.positions()
        for a in seen:
            k = env.possible_agents.index(a)
            assert np.linalg.norm(xy[k // A, k % A]) > 1000.0
    assert steps <= MAX_STEPS
    assert set(seen) == set(env.possible_agents)
    assert "timeout" in seen.values() or len(set(seen.values())) > 1


def test_bad_actions_are_clear_errors(env: MjnavParallelEnv) -> None:
    env.reset(seed=0)
    acts = _random(env)
    with pytest.raises(MjnavError, match="no action for live agents"):
        env.step({a: v for a, v in acts.items() if a != "robot_2"})
    with pytest.raises(MjnavError, match="unknown agents"):
        env.step({**acts, "robot_99": acts["robot_0"]})
    with pytest.raises(MjnavError, match="2 finite numbers"):
        env.step({**acts, "robot_1": np.array([np.nan, 0.0])})
    with pytest.raises(MjnavError, match="render_mode"):
        MjnavParallelEnv(env=env.nav, render_mode="human")


def test_render_without_mode_warns_and_returns_none(
    env: MjnavParallelEnv, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(env, "render_mode", None)  # as built without one (saves a compile)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


@pytest.mark.skipif(
    ctypes.util.find_library("OSMesa") is None,
    reason="libosmesa6 is not installed (apt-get install libosmesa6; `make sysdeps` does it)",
)
def test_render_rgb_array(env: MjnavParallelEnv, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0, "a blank frame"
    env.step(_random(env))
    assert env.render().shape == (64, 96, 3)


_NO_GL = """
import os
import sys
sys.path.insert(0, sys.argv[1])
from conftest import small_world_dict
from mjnav.errors import MjnavError
from mjnav.interop.pettingzoo import MjnavParallelEnv
from mjnav.worlds.schema import world_from_dict

env = MjnavParallelEnv(world_from_dict(small_world_dict(), source="small.yaml"), 2,
                       render_mode="rgb_array", config_overrides={"lidar.num_beams": 16})
# After mujoco's import (which itself rejects an unknown MUJOCO_GL): what render() is asked to use.
os.environ["MUJOCO_GL"] = "bogus"
try:
    env.render()
except MjnavError as e:
    print("MJNAV_ERROR", e)
"""


def test_render_without_gl_is_a_clear_error() -> None:
    # A fresh interpreter: the GL backend is chosen once per process.
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    tests_dir = os.path.dirname(os.path.abspath(__file__))
    p = subprocess.run(
        [sys.executable, "-c", _NO_GL, tests_dir],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("MJNAV_ERROR"))
    # One line naming the setting at fault (the wording is mjnav.eval.render.gl_backend's).
    assert "MUJOCO_GL" in line and "bogus" in line and "Traceback" not in p.stdout


_EXIT = """
import sys
sys.path.insert(0, sys.argv[1])
from conftest import small_world_dict
from mjnav.errors import MjnavError
from mjnav.interop.pettingzoo import MjnavParallelEnv
from mjnav.worlds.schema import world_from_dict

world = world_from_dict(small_world_dict(), source="small.yaml")
closed, kept = (
    MjnavParallelEnv(world, 2, render_mode="rgb_array", config_overrides={"lidar.num_beams": 16},
                     width=32, height=32)
    for _ in range(2)
)
try:
    for env in (closed, kept):
        env.reset(seed=0)
        env.render()
except MjnavError as e:
    print("NO_GL", e)
    sys.exit(0)
closed.close()
closed.close()  # twice is fine
assert closed._renderer is None
assert closed.render().shape == (32, 32, 3)  # a closed env renders again with a new renderer
closed.close()
print("RENDERED")
# `kept` is never closed: the env releases its renderer itself at exit, without a word.
"""


def test_renderer_is_released_by_close_and_at_exit() -> None:
    # A fresh interpreter, so that its exit (where unreleased EGL renderers used to print two
    # ignored Renderer.__del__ exceptions) is under test.
    tests_dir = os.path.dirname(os.path.abspath(__file__))
    p = subprocess.run(
        [sys.executable, "-c", _EXIT, tests_dir], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-2000:]
    if "NO_GL" in p.stdout:
        pytest.skip(f"no GL backend: {p.stdout.strip()}")
    assert "RENDERED" in p.stdout
    assert "Exception ignored" not in p.stderr and "Traceback" not in p.stderr, p.stderr[-2000:]
