"""The sim stage's structure: dynamics strategies, the observation layout, the typed per-agent state,
action checks, override messages, the registry and MJCF export of either dynamics model."""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import SMALL_BEAMS

from mjnav.errors import ConfigError, WorldError
from mjnav.sim import registry
from mjnav.sim.dynamics import Planar, Wheeled, get_dynamics
from mjnav.sim.env import TRAIN_OWNED_KEYS, check_override, make_env
from mjnav.sim.observation import ObsLayout
from mjnav.sim.robot import LidarSpec
from mjnav.sim.scene import SceneIndex, build_spec
from mjnav.sim.state import FIELDS, AgentInfo


@pytest.fixture(scope="module")
def quiet_env(small_world):
    # The same configuration as test_env's quiet_env: its programs come from the compile cache.
    return make_env(small_world, 3, lidar__num_beams=SMALL_BEAMS, lidar__noise=0.0)


# ---------------------------------------------------------------------------------------------
# Dynamics strategies


@pytest.mark.parametrize("name", ["planar", "wheeled"])
def test_dynamics_pose_writers_agree(small_world, name):
    """C pose writer (export, render), jitted pose writer (restarts) and pose reader agree."""
    dyn = get_dynamics(name)
    model = build_spec(small_world, 3, dynamics=name, lidar=LidarSpec(num_beams=4)).compile()
    ix = SceneIndex.from_model(model, 3, 4)
    assert ix.dynamics == name and ix.dyn is dyn
    poses = np.array([[1.0, 1.0, 0.3], [5.0, 1.0, -2.0], [4.5, 3.2, 3.0]])
    data = mujoco.MjData(model)
    dyn.set_poses_c(model, data, ix, poses, np.ones((3, 2)))
    read = np.asarray(dyn.poses(jnp.asarray(data.qpos, jnp.float32), ix))
    np.testing.assert_allclose(read, poses, atol=1e-5)

    from mjnav.sim._mjx import mjx

    mdata = mjx.make_data(mjx.put_model(model))
    mask = jnp.array([True, False, True])
    out = dyn.write_poses(mdata, ix, jnp.asarray(poses[:, :2]), jnp.asarray(poses[:, 2]), mask)
    got = np.asarray(dyn.poses(out.qpos, ix))
    np.testing.assert_allclose(got[mask], poses[np.asarray(mask)], atol=1e-5)
    np.testing.assert_allclose(got[1], np.asarray(dyn.poses(mdata.qpos, ix))[1])


def test_dynamics_scene_hooks(small_world):
    planar = build_spec(small_world, 2, dynamics="planar").compile()
    wheeled = build_spec(small_world, 2, dynamics="wheeled").compile()
    gravity = int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    contact = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    assert planar.opt.disableflags & gravity and planar.opt.disableflags & contact
    assert not wheeled.opt.disableflags & (gravity | contact)
    assert planar.nu == 6 and planar.npair == 0
    assert wheeled.nu == 4 and wheeled.npair > 0
    assert isinstance(get_dynamics("planar"), Planar) and isinstance(
        get_dynamics("wheeled"), Wheeled
    )
    with pytest.raises(ConfigError, match="unknown dynamics 'hover'"):
        get_dynamics("hover")


# ---------------------------------------------------------------------------------------------
# Observation layout


def test_obs_layout_slices_cover_the_vector():
    lay = ObsLayout(num_beams=3, frames=2)
    assert lay.frame_size == 8 and lay.size == 16
    obs = np.arange(lay.size)
    parts = lay.split(obs)
    assert np.concatenate(list(parts.values())).tolist() == obs.tolist()
    assert [len(v) for v in parts.values()] == [6, 4, 2, 4]
    frames = lay.split_frames(obs[None])
    assert frames["goal_dir"].shape == (1, 2, 2) and frames["goal_dir"][0, 1].tolist() == [8, 9]
    assert lay.split_frame(np.arange(8))["vel"].tolist() == [6, 7]


def test_obs_layout_is_shared(quiet_env):
    from mjnav.export import PolicyLayout
    from mjnav.learn.networks import observation_size_for

    lay = quiet_env.layout
    assert quiet_env.observation_size == lay.size == observation_size_for(SMALL_BEAMS, 4)
    p = PolicyLayout(SMALL_BEAMS, 4, 270.0, 0.06, 20.0, 0.6, 1.5)
    assert p.observation_size == lay.size


# ---------------------------------------------------------------------------------------------
# Typed per-agent state, action checks


PLACE_POSES = jnp.array([[1.0, 1.0, 0.0], [5.0, 1.0, 1.0], [4.5, 3.2, 3.0]])
NAN_ACTION = jnp.array([[jnp.nan, 0.5], [0.3, 0.2], [0.1, jnp.nan]])
STOP_ACTION = jnp.array([[-1.0, 0.0], [0.3, 0.2], [-1.0, 0.0]])  # (v, omega) = (0, 0) for 0 and 2


@pytest.fixture(scope="module")
def states(quiet_env):
    """reset, step, place, and steps with NaN and with stop actions: one compiled program."""
    env = quiet_env

    def run(key: jax.Array) -> tuple:
        s0 = env.reset(key)
        # One traced step, vmapped over three actions (one compilation instead of three).
        actions = jnp.stack([jnp.zeros((3, 2)), NAN_ACTION, STOP_ACTION])
        out = jax.vmap(lambda a: env.step(s0, a))(actions)
        s1, s_nan, s_stop = (jax.tree.map(lambda x, k=k: x[k], out) for k in range(3))
        s2 = env.place(s1, PLACE_POSES, jnp.array([[1.0, 3.5], [3.0, 3.5], [5.3, 0.7]]))
        return s0, s1, s2, s_nan, s_stop

    return jax.jit(run)(jax.random.PRNGKey(0))


def test_agent_info_is_the_per_agent_state_everywhere(states):
    s0, s1, s2 = states[:3]
    types = [jax.tree.map(lambda x: (x.shape, x.dtype), s.info) for s in (s0, s1, s2)]
    assert types[0] == types[1] == types[2]  # type-stable: one compilation of a training loop
    for s in (s0, s1, s2):
        agent = AgentInfo.from_info(s.info)
        assert set(agent.to_info()) == set(FIELDS) <= set(s.info)
    fresh = AgentInfo.from_info(s2.info)
    assert (np.asarray(fresh.steps) == 0).all() and not np.asarray(fresh.parked).any()
    np.testing.assert_allclose(fresh.end_xy, PLACE_POSES[:, :2])
    assert (np.asarray(s1.info["steps"]) == 1).all()


def test_nan_action_is_the_stop_command(quiet_env, states):
    a, b = states[3], states[4]
    assert np.isfinite(a.obs).all() and np.isfinite(a.pipeline_state.qpos).all()
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    cmd = np.asarray(quiet_env.action_to_command(NAN_ACTION))
    np.testing.assert_array_equal(cmd[[0, 2]], 0.0)
    assert (cmd[1] > 0).all()


def test_wrong_action_shape_is_a_clear_error(quiet_env):
    s = jax.eval_shape(quiet_env.reset, jax.random.PRNGKey(0))
    for bad in (jnp.zeros((3,)), jnp.zeros((2, 3)), jnp.zeros((4, 3, 2))):
        with pytest.raises(ConfigError, match=r"^env.step action: expected shape \(3, 2\).*got \("):
            jax.eval_shape(quiet_env.step, s, bad)


def test_wrong_discrete_action_shape(small_world):
    env = make_env(small_world, 3, lidar__num_beams=8, action_space="discrete")
    s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    with pytest.raises(ConfigError, match=r"expected shape \(3,\).*got \(3, 2\)"):
        jax.eval_shape(env.step, s, jnp.zeros((3, 2)))
    jax.eval_shape(env.step, s, jnp.zeros((3, 1), jnp.int32))  # a column of indices is fine


# ---------------------------------------------------------------------------------------------
# Configuration overrides


def test_override_type_errors_name_field_type_and_value(small_world):
    with pytest.raises(ConfigError) as e:
        make_env(small_world, 3, config_overrides={"lidar.noise": "abc"})
    msg = str(e.value)
    assert "lidar.noise" in msg and "'abc'" in msg and "a number" in msg
    assert "ConfigDict" not in msg and "FieldReference" not in msg and "type" not in msg.lower()
    with pytest.raises(
        ConfigError, match=r"lidar\.num_beams: invalid value 2\.5: expected an integer"
    ):
        make_env(small_world, 3, config_overrides={"lidar.num_beams": 2.5})
    with pytest.raises(ConfigError, match=r"randomize\.enabled: .*expected a boolean"):
        make_env(small_world, 3, config_overrides={"randomize.enabled": "yes"})
    with pytest.raises(
        ConfigError, match=r"lidar: is a section; set one of its keys \(.*lidar\.noise"
    ):
        make_env(small_world, 3, config_overrides={"lidar": 5})


def test_training_owned_keys_point_to_set():
    with pytest.raises(ConfigError, match=r"lidar\.num_beams: .*use --set num_beams=32"):
        check_override("lidar.num_beams", 32, owned=TRAIN_OWNED_KEYS)
    with pytest.raises(ConfigError, match="lidar.noise: invalid value 'abc'"):
        check_override("lidar.noise", "abc", owned=TRAIN_OWNED_KEYS)
    check_override("lidar.noise", 0.01, owned=TRAIN_OWNED_KEYS)  # fine
    check_override("lidar.num_beams", 32)  # not owned by this caller


# ---------------------------------------------------------------------------------------------
# Registry


def test_registry_config_and_errors():
    assert set(registry.ALL_ENVS) >= {"swap", "tube", "multi"}
    cfg = registry.get_default_config("swap")
    cfg.lidar.num_beams = 3
    assert registry.get_default_config("swap").lidar.num_beams == 1081  # a fresh copy each time
    with pytest.raises(WorldError, match="unknown environment"):
        registry.load("atlantis")
    with pytest.raises(ConfigError, match="num_agents=N by keyword"):
        registry.load("swap", 8)


def test_registry_load_applies_config_and_overrides():
    import mjnav

    cfg = registry.get_default_config("tube")
    cfg.max_steps = 7
    env = mjnav.load("tube", cfg, {"lidar.num_beams": 8}, num_agents=2, lidar__noise=0.0)
    assert env.num_agents == 2 and env.config.max_steps == 7
    assert env.lidar.num_beams == 8 and env.lidar.noise == 0.0


# ---------------------------------------------------------------------------------------------
# Export


def _export(tmp_path, dynamics: str):
    from mjnav.cli.worlds import cmd_export

    out = tmp_path / f"{dynamics}.xml"
    args = argparse.Namespace(
        world="tube", agents=2, beams=8, seed=3, dynamics=dynamics, output=str(out), force=False
    )
    cmd_export(args)
    model = mujoco.MjModel.from_xml_path(str(out))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
    mujoco.mj_forward(model, data)
    return model, data, SceneIndex.from_model(model, 2, 8)


def test_export_wheeled_has_gravity_contacts_and_wheel_motors(tmp_path, capsys):
    model, data, ix = _export(tmp_path, "wheeled")
    assert "wheeled dynamics" in capsys.readouterr().out
    assert ix.dynamics == "wheeled" and model.nu == 4 and model.npair > 0
    assert model.opt.gravity[2] < 0
    assert not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    assert not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    assert model.nsensor == 2 * 8
    start = np.asarray(get_dynamics("wheeled").poses(jnp.asarray(data.qpos), ix))
    # Both wheels of robot 0 at 10 rad/s for 1 s: it drives forward about 0.35 m on the floor.
    for _ in range(int(round(1.0 / model.opt.timestep))):
        data.ctrl[ix.act_wheel_l[0]] = data.ctrl[ix.act_wheel_r[0]] = 10.0
        mujoco.mj_step(model, data)
    end = np.asarray(get_dynamics("wheeled").poses(jnp.asarray(data.qpos), ix))
    heading = np.array([np.cos(start[0, 2]), np.sin(start[0, 2])])
    forward = float((end[0, :2] - start[0, :2]) @ heading)
    assert 0.2 < forward < 0.4
    assert abs(data.qpos[ix.qpos_root[0] + 2]) < 0.02  # stays on the floor
    np.testing.assert_allclose(end[1], start[1], atol=5e-3)  # robot 1 stands still


def test_export_planar_keyframe_matches_reset(tmp_path, capsys):
    model, data, ix = _export(tmp_path, "planar")
    assert ix.dynamics == "planar" and model.nu == 6
    env = make_env("tube", 2, lidar__num_beams=8)
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    np.testing.assert_allclose(data.qpos[ix.qpos_x], np.asarray(env.poses(s.pipeline_state))[:, 0])
    np.testing.assert_allclose(env.start_poses(3), np.asarray(env.poses(s.pipeline_state)))
    assert "start" in env.export_spec(seed=0).to_xml()
    assert "<key" not in env.export_spec().to_xml()


def test_wheeled_env_renders(open_wheeled_env):
    from mjnav.eval.policies import gap_follower
    from mjnav.eval.render import gl_available, render_rollout

    if not gl_available():
        pytest.skip("no GL backend")
    # test_dynamics' wheeled env: its reset and step are compiled once for both files.
    env = open_wheeled_env
    frames = render_rollout(
        env, gap_follower(env), jax.random.PRNGKey(0), 2, None, width=96, height=64
    )
    assert len(frames) == 3 and frames[-1].shape == (64, 96, 3)
    assert len(np.unique(frames[-1].reshape(-1, 3), axis=0)) > 10
