"""Shared fixtures: small worlds that compile fast on CPU."""

from __future__ import annotations

import os

# Tests run on the CPU, and must see the same float32 numerics as a GPU run would.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One persistent XLA cache for this pytest session (fresh each session, so every program still
# compiles once per run): tests and the CLI subprocesses they start compile many identical programs
# (the same small env's step, the smoke trainer), which then load instead of compiling again.
# The process that made it removes it when the session ends (``pytest_sessionfinish``).
_OWN_CACHE: str | None = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import tempfile

    # pytest -n: the controller makes it, and its workers inherit the variable and share the
    # folder (JAX writes each entry atomically).
    _OWN_CACHE = tempfile.mkdtemp(prefix="mjnav-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE
# Every program, however small: at a 0.5 s threshold 566 small programs compiled again in later
# tests and CLI subprocesses, 65 s in all (compile log of 31ab1cb, docs/benchmarks.md).
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import pytest  # noqa: E402

from mjnav.cli import compile_log  # noqa: E402

# MJNAV_COMPILE_LOG=FILE: every compilation of the suite, with the test that caused it (the CLI
# processes tests start log theirs too); docs/benchmarks.md reads it.
compile_log.install_from_env()

from mjnav.worlds.schema import World, world_from_dict  # noqa: E402

SMALL_BEAMS = 32


def small_world_dict() -> dict:
    """A 6 x 4 m room with one rotated box and one pillar, six random-pairing nodes, 3 agents."""
    return {
        "name": "small",
        "arena": {"width": 6, "height": 4},
        "obstacles": [
            {"type": "box", "center": [3, 2], "size": [0.5, 1.0], "angle": 30},
            {"type": "circle", "center": [1.5, 3], "radius": 0.3},
        ],
        "nodes": [[0.7, 0.7], [5.3, 0.7], [5.3, 3.3], [0.7, 2.0], [3.0, 3.5], [4.5, 2.0]],
        "agents": [3],
    }


@pytest.fixture(scope="session")
def small_world() -> World:
    return world_from_dict(small_world_dict(), source="small.yaml")


@pytest.fixture(scope="session")
def small_env(small_world):
    from mjnav.sim.env import make_env

    return make_env(small_world, 3, lidar__num_beams=SMALL_BEAMS)


TINY_BEAMS = 16


def tiny_world_dict(name: str = "tiny") -> dict:
    """A 4 x 3 m room with one pillar and four nodes: compiles and runs fast."""
    return {
        "name": name,
        "arena": {"width": 4, "height": 3},
        "obstacles": [{"type": "circle", "center": [2.0, 1.5], "radius": 0.25}],
        "nodes": [[0.6, 0.6], [3.4, 0.6], [3.4, 2.4], [0.6, 2.4]],
        "agents": [2],
    }


@pytest.fixture(scope="session")
def tiny_env():
    """Two robots in the tiny room, 16 beams without noise, 60-step episodes: one configuration
    for test_evaluate, test_render and test_policy_export, so its reset and step compile once."""
    from mjnav.sim.env import make_env

    return make_env(
        world_from_dict(tiny_world_dict()),
        2,
        lidar__num_beams=TINY_BEAMS,
        lidar__noise=0.0,
        max_steps=60,
    )


# An 8 x 8 m open arena with two wheeled Kobukis (test_dynamics drives them, test_sim_structure
# renders them): one configuration, so its programs compile once per run.
OPEN_WORLD = {
    "name": "open",
    "arena": {"width": 8, "height": 8},
    "obstacles": [],
    "nodes": [[2.0, 2.0], [6.0, 6.0], [2.0, 6.0], [6.0, 2.0]],
    "agents": [2],
}


def wheeled_env(**kw):
    """The wheeled open-arena env (8 beams, long episodes, a goal tolerance that keeps them driving)
    with config overrides ``kw``."""
    from mjnav.sim.env import make_env

    kw.setdefault("lidar__num_beams", 8)
    kw.setdefault("max_steps", 1000)
    kw.setdefault("goal_tolerance", 0.01)  # keep the agents driving
    return make_env(world_from_dict(OPEN_WORLD), 2, dynamics="wheeled", **kw)


@pytest.fixture(scope="session")
def open_wheeled_env():
    return wheeled_env()


# Long tests that run before the other long ones, in this order: the smoke preset's trainer (the
# update most tests train with) and the small A2C trainer. Their programs serve later tests of the
# same worker from memory (test_increment's run compiles into a cache folder of its own, so the
# suite's compile cache cannot serve it), and the other worker through the compile cache once they
# are compiled: started later, it does not compile them a second time at the same moment.
FIRST = (
    "test_bench.py::test_train_bench_times_the_update_with_learning",
    "test_ppo.py::test_a2c_loss_decreases_on_a_fixed_batch",
)


def _first(item: pytest.Item) -> int:
    return next((i for i, name in enumerate(FIRST) if item.nodeid.endswith(name)), len(FIRST))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Remove the session's compile cache (tens of MiB), where this process made it: the
    controller of ``pytest -n`` ends after its workers."""
    if _OWN_CACHE is not None and "PYTEST_XDIST_WORKER" not in os.environ:
        import shutil

        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The long (slow-marked) tests first, where a run holds them (``make test-slow``, ``make
    test-all``; ``make test`` leaves them out): on both cores (``-n 2``) a long test started last
    would leave one core idle while it ends. ``pytest -n 2 --dist worksteal`` hands
    the first half of this order to one worker (it steals from the other's end), so the long tests
    share one process and its compiled programs."""
    items.sort(key=lambda item: (item.get_closest_marker("slow") is None, _first(item)))


# A rollout of a randomly initialised network policy (64 beams, no lidar noise, two robots in the
# tiny room, two worlds) recorded for a ROS 2 bag, with the run, its numpy export and the bag: one
# compilation shared by test_rosbag.py and test_drive_bag.py (issue 29 §1, §2).
BAG_BEAMS, BAG_STEPS, BAG_WORLDS = 64, 12, 2


@pytest.fixture(scope="session")
def bag_rollout(tmp_path_factory):
    import jax
    from test_policy_export import _random_params

    from mjnav.eval.evaluate import policy_from_arg
    from mjnav.eval.rollout import evaluate_episodes
    from mjnav.export import export_numpy
    from mjnav.interop.rosbag import bag_trace, write_bag
    from mjnav.learn.config import make_config
    from mjnav.learn.runs import save_run
    from mjnav.sim.env import make_env

    tmp = tmp_path_factory.mktemp("bag")
    spec, params = _random_params(BAG_BEAMS, 3)
    run = save_run(
        tmp / "run", make_config("smoke", num_beams=BAG_BEAMS, out=str(tmp)), params, spec, []
    )
    npz = export_numpy(run, tmp / "policy.npz")
    env = make_env(
        world_from_dict(tiny_world_dict()), 2, lidar__num_beams=BAG_BEAMS, lidar__noise=0.0,
        max_steps=60,
    )  # fmt: skip
    policy = policy_from_arg(str(run), env)
    result = evaluate_episodes(
        env, policy, jax.random.PRNGKey(1), BAG_WORLDS, None, BAG_STEPS, trace=bag_trace(env)
    )
    bag = write_bag(tmp / "rollout.mcap", env, result)
    return {"env": env, "run": run, "npz": npz, "result": result, "bag": bag}
