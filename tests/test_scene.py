"""Every world compiles for each of its agent counts; exported MJCF loads and steps in MuJoCo C."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjnav
from mjnav.sim import registry
from mjnav.sim._mjx import mjx
from mjnav.sim.env import make_env
from mjnav.sim.robot import KOBUKI_MASS, LidarSpec
from mjnav.sim.scene import SceneIndex, build_spec
from mjnav.worlds import get_world, list_worlds

CASES = [(w, n) for w in list_worlds() for n in get_world(w).agent_counts]


def test_all_paper_worlds_present():
    expected = {
        "tube",
        "room",
        "four_rooms",
        "hall",
        "roblab",
        "swap",
        "intersection",
        "bottleneck",
        "constriction",
        "multi",
    }
    assert expected <= set(list_worlds())


@pytest.mark.parametrize("world_name, agents", CASES)
def test_world_compiles_for_agent_count(world_name, agents):
    world = get_world(world_name)
    world.validate_for(agents, 0.176)
    model = build_spec(world, agents).compile()
    index = SceneIndex.from_model(model, agents, 0)
    assert len(index.qpos_x) == agents and model.nu == 3 * agents
    assert model.ngeom >= len(world.boxes) + len(world.circles) + 1
    mjx.put_model(model)  # the MJX model builds too


@pytest.mark.parametrize("world_name", registry.ALL_ENVS)
def test_registered_world_loads_at_its_default_agent_count(world_name):
    # Through the playground-style registry (mjnav.load), as a user of the README would. Every agent
    # count of every world builds its MJX model in test_world_compiles_for_agent_count;
    # test_world_files checks that the start nodes fit them.
    default = mjnav.load(world_name, lidar__num_beams=16)
    assert default.num_agents == registry.agent_counts(world_name)[0]
    assert default.observation_size == 4 * (16 + 5)


def test_every_registered_world_resets_and_steps_under_jit():
    """Every world, with two robots (robot-robot contacts included), resets and steps under jit.

    The planar worlds' models do not depend on the world (NavEnv.can_step), so one compiled
    program steps all ten, each instance with its own world's walls and nodes (the training batch
    does the same): one compilation of 15-20 s on a 2-core CPU instead of ten of 9-15 s.
    """
    from mjnav.learn.agent_batch import AgentBatchEnv, WorldSlot

    envs = [mjnav.load(w, lidar__num_beams=16, num_agents=2) for w in registry.ALL_ENVS]
    batch = AgentBatchEnv([WorldSlot(e, 1) for e in envs], max_padding=float("inf"))
    assert len(batch.groups) == 1 and batch.num_envs == 2 * len(envs)
    N = batch.num_envs

    def reset_and_step(key):
        s = batch.step(batch.reset(jax.random.split(key, N)), jnp.zeros((N, 2)))
        inner = s.info["inner"][0]
        return s, jax.vmap(batch.groups[0].env.poses)(inner.pipeline_state), inner.info["parked"]

    s, poses, parked = jax.jit(reset_and_step)(jax.random.PRNGKey(0))
    assert s.obs.shape == (N, 4 * (16 + 5))
    assert s.reward.shape == (N,) and s.done.shape == (N,)
    assert np.isfinite(s.obs).all() and np.isfinite(s.reward).all()
    assert not bool(parked.any())
    for w, env in enumerate(envs):  # each robot stands in its own world (instance w's)
        xy = np.asarray(poses[w, :, :2])
        assert ((xy > 0) & (xy < [env.world.width, env.world.height])).all(), (env.world.name, xy)


def test_export_loads_and_steps_in_c(tmp_path, small_world):
    env = make_env(small_world, 3, lidar__num_beams=45)
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    poses = np.asarray(env.poses(s.pipeline_state))
    path = tmp_path / "world.xml"
    path.write_text(env.export_spec(poses).to_xml())
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nsensor == 3 * 45
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
    mujoco.mj_forward(model, data)
    ix = SceneIndex.from_model(model, 3, 45)
    np.testing.assert_allclose(data.qpos[ix.qpos_x], poses[:, 0], atol=1e-6)
    ranges = data.sensordata[ix.sensor_adr]
    assert (ranges > 0).all()  # walls all around: every beam returns
    # Drive robot 0 forward with its velocity actuators for 20 steps; it moves along its heading.
    yaw = poses[0, 2]
    data.ctrl[ix.act_x[0]], data.ctrl[ix.act_y[0]] = 0.3 * np.cos(yaw), 0.3 * np.sin(yaw)
    for _ in range(20):
        mujoco.mj_step(model, data)
    moved = np.array([data.qpos[ix.qpos_x[0]] - poses[0, 0], data.qpos[ix.qpos_y[0]] - poses[0, 1]])
    assert np.linalg.norm(moved) == pytest.approx(0.3 * 20 * model.opt.timestep, rel=0.1)
    assert np.isfinite(data.qpos).all()


def test_robot_model_facts():
    model = build_spec(
        get_world("tube"), 1, lidar=LidarSpec(num_beams=3), lidar_sensors=True
    ).compile()
    base = model.body("robot0/base").id
    mass = model.body_subtreemass[base]
    assert mass == pytest.approx(KOBUKI_MASS, rel=1e-6)
    hull = model.geom("robot0/hull")
    assert hull.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE and hull.size[0] == pytest.approx(0.176)
    assert model.geom_rgba[hull.id, 3] > 0  # mj_ray ignores fully transparent geoms
    assert model.nmat >= 1  # MJX's ray caster needs at least one material
    for side, y in (("left", 0.115), ("right", -0.115)):
        b = model.body(f"robot0/{side}_wheel")
        assert b.pos[1] == pytest.approx(y)  # separation 0.230 m
        assert model.geom(f"robot0/{side}_wheel").size[0] == pytest.approx(0.035)
