"""The resumable PPO loop: checkpoints, resume, the saved policy acts as the live state (the kills
and Ctrl-C: test_interrupts.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.errors import ConfigError
from mjnav.learn.config import make_config
from mjnav.learn.loop import train
from mjnav.learn.runs import load_run, make_policy


def tiny(out, updates: int, **kw):
    # smoke preset: 64 agents x 16 steps = 1024 agent-steps per update; no warm-up on resume or
    # from trained weights (tests/test_world_mix.py tests it)
    kw.setdefault("warmup_steps", 0)
    return make_config("smoke", out=str(out), num_timesteps=1024 * updates, **kw)


def test_resume_continues_steps_and_curve(tmp_path):
    """A time-limited run stops after one update with a checkpoint; resume continues the step
    count, the curve and its wall clock; the saved and shipped policies act like the live state."""
    from mjnav.learn.runs import ship_policy

    out = tmp_path / "run"
    msgs: list[str] = []
    state, spec, rec = train(
        tiny(out, 3), checkpoint_every=100, time_limit_s=1e-6, progress_bar=False, log=msgs.append
    )
    assert int(state.env_steps) == 1024 and [r["update"] for r in rec] == [1]
    assert "time limit" in msgs[-1] and (out / "checkpoints" / "1").is_dir()
    assert {"world/tube_2/goal_rate", "success/mean_over_worlds", "time/wall_s"} <= set(rec[0])
    with pytest.raises(ConfigError, match="already holds a run"):
        train(tiny(out, 3), progress_bar=False)
    # The first session's provenance survives a resume that does not repeat --init-from.
    saved = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**saved, "init_from": "some/policy"}))
    state2, _, rec2 = train(
        tiny(out, 3), resume=True, checkpoint_every=1, progress_bar=False, log=lambda s: None
    )
    assert json.loads((out / "config.json").read_text())["init_from"] == "some/policy"
    assert int(state2.env_steps) == 3072 and [r["update"] for r in rec2] == [2, 3]
    assert rec2[0]["time/wall_s"] > rec[0]["time/wall_s"]  # the wall clock carries over
    curve = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    assert [r["update"] for r in curve] == [1, 2, 3]
    assert {"episode/goal_rate", "reward/dist", "loss/total_loss", "perf/agent_steps_per_s"} <= set(
        curve[-1]
    )
    assert any((out / "tb").iterdir())  # TensorBoard event file written

    # The saved policy file and the shipped policy reproduce the trained state's actions exactly.
    cfg, spec, params = load_run(out)
    obs_size = 4 * (cfg.num_beams + 5)
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, obs_size)) * 3
    a_saved = make_policy(spec, params, obs_size)(obs, jax.random.PRNGKey(1))
    live = (state2.normalizer_params, state2.params.policy, state2.params.value)
    a_live = make_policy(spec, live, obs_size)(obs, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(a_saved), np.asarray(a_live))
    dest = ship_policy(out, tmp_path / "ship", {"note": "t"})
    assert not (dest / "params.msgpack").exists() and (dest / "policy.msgpack").exists()
    card = json.loads((dest / "card.json").read_text())
    assert card["note"] == "t" and card["last_update"]["agent_steps"] == 3072
    _, spec2, shipped = load_run(dest)
    a_ship = make_policy(spec2, shipped, obs_size)(obs, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(a_ship), np.asarray(a_live))
    assert (dest / "policy.msgpack").stat().st_size < 0.6 * (out / "params.msgpack").stat().st_size


def test_resume_without_run_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="no run to resume"):
        train(tiny(tmp_path / "none", 1), resume=True, progress_bar=False)


def test_resume_with_another_network_is_refused(tmp_path):
    from mjnav.errors import MjnavError

    out = tmp_path / "run"
    train(tiny(out, 1), checkpoint_every=1, progress_bar=False)
    with pytest.raises(ConfigError, match="num_beams: 64 there, 32 now"):
        train(tiny(out, 2, num_beams=32), resume=True, progress_bar=False, log=lambda s: None)
    # A checkpoint that does not fit the network its config.json names (files mixed by hand).
    saved = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**saved, "num_beams": 32}))
    with pytest.raises(MjnavError, match="cannot restore"):
        train(tiny(out, 2, num_beams=32), resume=True, progress_bar=False, log=lambda s: None)
    with pytest.raises(ConfigError, match="learning_rate"):
        train(tiny(out, 2, num_beams=32, learning_rate=1e-4), resume=True, progress_bar=False)


@pytest.mark.slow
def test_a2c_loss_decreases_on_a_fixed_batch(tmp_path):
    """A2C (PPO machinery, one whole-batch step, no clipping) descends its loss on one fixed batch."""
    from brax.training.acme import running_statistics
    from test_cost import both_unrolls

    from mjnav.learn.ppo import make_learner

    # The smoke preset's batch (64 agents x 16 steps) of test_cost's rollout test: one program
    # for the two, through the compile cache.
    cfg = tiny(tmp_path / "a2c", 1, algo="a2c")
    env, _, state, (_, (_, data)) = both_unrolls(cfg)
    _, _, _, _, grad_step = make_learner(cfg, env)
    data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)
    norm = running_statistics.update(state.normalizer_params, data.observation)
    key = jax.random.PRNGKey(3)  # one loss key: the batch and its sampling stay fixed
    step = jax.jit(lambda p, o: grad_step(p, norm, data, key, optimizer_state=o))
    params, opt, losses = state.params, state.optimizer_state, []
    for _ in range(25):
        (loss, _), params, opt = step(params, opt)
        losses.append(float(loss))
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-5:]) < losses[0] - 0.05 * abs(losses[0]), losses
    # And the A2C loop runs its updates end to end: the small A2C run of test_increment and
    # test_learn_runs (8 agents, unroll 8), whose compiled update is shared with theirs (in this
    # process or through the compile cache).
    small = make_config(
        "smoke",
        algo="a2c",
        worlds=("tube:2:4",),
        unroll_length=8,
        num_timesteps=2 * 64,
        out=str(tmp_path / "a2c"),
    )
    state, _, rec = train(small, progress_bar=False, log=lambda s: None)
    assert int(state.env_steps) == 2 * 64 and len(rec) == 2
    assert np.isfinite(rec[-1]["loss/total_loss"])


def test_success_tracker_pools_a_window_per_world():
    from mjnav.learn.loop import SuccessTracker

    t = SuccessTracker(["tube_2", "room_5"], window=2)
    assert t.mean() == 0.0 and not t.reached(0.5)  # no evidence never passes
    t.add({"world/tube_2/goals": 1.0, "world/tube_2/ended": 4.0})
    assert t.rates() == {"tube_2": 0.25, "room_5": 0.0}
    t.add(
        {
            "world/tube_2/goals": 3.0,
            "world/tube_2/ended": 4.0,
            "world/room_5/goals": 2.0,
            "world/room_5/ended": 2.0,
        }
    )
    assert t.rates() == {"tube_2": 0.5, "room_5": 1.0} and t.mean() == 0.75
    t.add({"world/tube_2/goals": 4.0, "world/tube_2/ended": 4.0})  # first tube update leaves
    assert t.rates()["tube_2"] == 7.0 / 8.0 and t.reached(0.9) and not t.reached(0.95)
    m = t.metrics()
    assert m["success/mean_over_worlds"] == pytest.approx(0.9375)
    assert m["world/room_5/goal_rate"] == 1.0
    with pytest.raises(ConfigError, match="success_window"):
        SuccessTracker(["a"], window=0)


def test_init_from_policy_loads_its_weights_and_refuses_another_network(tmp_path):
    """Fine-tuning starts from the shipped policy's normaliser and policy; other beams are refused.
    Whether a source holds the value network (a run does, a shipped policy does not) is known, so
    the loop can say that a shipped policy's critic starts untrained."""
    from mjnav.learn.loop import start_from_policy
    from mjnav.learn.ppo import make_trainer
    from mjnav.learn.runs import holds_value, save_run

    source = Path(__file__).resolve().parents[1] / "assets" / "policies" / "cpu_known64"
    _, _, loaded = load_run(source)
    beams = len(loaded[0].mean) // 4 - 5
    cfg = make_config("smoke", worlds=("tube:2:2",), num_beams=beams, unroll_length=4)
    _, spec, _, init, _ = make_trainer(cfg)
    fresh = init(jax.random.PRNGKey(0))
    state = start_from_policy(fresh, spec, source)
    for got, want in zip(
        jax.tree_util.tree_leaves(state.params.policy),
        jax.tree_util.tree_leaves(loaded[1]),
        strict=True,
    ):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    np.testing.assert_array_equal(np.asarray(state.normalizer_params.mean), loaded[0].mean)
    # The value network has no saved weights in a shipped policy: it stays as initialised.
    for got, want in zip(
        jax.tree_util.tree_leaves(state.params.value),
        jax.tree_util.tree_leaves(fresh.params.value),
        strict=True,
    ):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert jax.tree.map(lambda x: x.dtype, state) == jax.tree.map(lambda x: x.dtype, fresh)
    assert not holds_value(source)
    params = (state.normalizer_params, state.params.policy, state.params.value)
    assert holds_value(save_run(tmp_path / "run", cfg, params, spec, []))

    other = make_config("smoke", worlds=("tube:2:2",), num_beams=beams + 8, unroll_length=4)
    _, other_spec, _, other_init, _ = make_trainer(other)
    with pytest.raises(ConfigError, match="num_beams"):
        start_from_policy(other_init(jax.random.PRNGKey(0)), other_spec, source)


@pytest.mark.slow
def test_damaged_checkpoint_falls_back_to_the_newest_intact_one(tmp_path):
    """Truncated files in the latest checkpoint: said so (naming it), set aside, the previous one
    resumes; a save a kill cut off (``*.orbax-checkpoint-tmp*``) is cleaned up."""
    out = tmp_path / "run"
    train(tiny(out, 2), checkpoint_every=1, progress_bar=False, log=lambda s: None)
    for f in (out / "checkpoints" / "2").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    # pack-run verifies what it packs: the intact older checkpoint goes, the damaged one is said.
    from mjnav.learn.runs import pack_run, read_best

    packed: list[str] = []
    _, members = pack_run(out, tmp_path / "run.tar.gz", log=packed.append)
    assert "checkpoints/1" in members and "checkpoints/2" not in members
    assert "checkpoints/2: damaged checkpoint" in "\n".join(packed)
    best_before = read_best(out)
    cut = out / "checkpoints" / "3.orbax-checkpoint-tmp-1700000000"
    cut.mkdir()
    msgs: list[str] = []
    state, _, rec = train(
        tiny(out, 3), resume=True, checkpoint_every=1, progress_bar=False, log=msgs.append
    )
    text = "\n".join(msgs)
    assert "checkpoints/2: damaged checkpoint" in text and "resuming from update 1" in text
    assert "resumed from update 1" in text and not cut.exists()
    if best_before["update"] == 2:  # the best of the discarded timeline does not survive it
        assert "best.json: its update 2 is past the resumed update 1" in text
    best = read_best(out)
    assert best is None or (out / "best" / str(best["update"])).is_dir()
    assert (out / "damaged" / "2").is_dir()  # kept, not deleted
    assert [r["update"] for r in rec] == [2, 3] and int(state.env_steps) == 3072
    curve = [
        json.loads(line)["update"] for line in (out / "progress.jsonl").read_text().splitlines()
    ]
    assert curve == [1, 2, 3]


def test_failed_start_leaves_nothing_that_blocks_the_retry(tmp_path):
    """A bad --init-from fails before anything is written; a start killed before its first
    checkpoint (config.json, network.json, empty checkpoints/) is taken over by the retry."""
    out = tmp_path / "run"
    other = tmp_path / "other_frames"
    shutil.copytree(Path(__file__).resolve().parents[1] / "assets" / "policies" / "default", other)
    spec = json.loads((other / "network.json").read_text())
    (other / "network.json").write_text(json.dumps({**spec, "num_beams": 64, "frames": 2}))
    with pytest.raises(ConfigError, match="frames: 2 there, 4 here"):
        train(tiny(out, 1, init_from=str(other)), progress_bar=False, log=lambda s: None)
    assert not (out / "config.json").exists() and not (out / "checkpoints").exists()
    # What a kill -9 during the first update leaves behind.
    out.mkdir(exist_ok=True)
    (out / "config.json").write_text(tiny(out, 1).to_json())
    (out / "network.json").write_text(json.dumps(spec))
    (out / "checkpoints").mkdir()
    msgs: list[str] = []
    state, _, _ = train(tiny(out, 1), progress_bar=False, log=msgs.append)
    assert int(state.env_steps) == 1024 and any("never reached a checkpoint" in m for m in msgs)
    with pytest.raises(ConfigError, match="already holds a run"):  # a run with checkpoints stays
        train(tiny(out, 1), progress_bar=False, log=lambda s: None)


def test_best_checkpoint_ships_and_a_packed_run_resumes_elsewhere(tmp_path):
    """best.json marks the best windowed success of the curve and ``ship_policy(best=True)`` ships
    it; ``pack_run`` -> unpack in another folder -> resume continues the step count and the curve."""
    import tarfile

    from mjnav.learn.config import resumed_config
    from mjnav.learn.runs import load_config, pack_run, ship_policy

    out = tmp_path / "run"
    train(tiny(out, 3), checkpoint_every=2, progress_bar=False, log=lambda s: None)
    curve = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    best = json.loads((out / "best.json").read_text())
    successes = [r["success/mean_over_worlds"] for r in curve]
    assert best["success"] == max(successes)
    assert best["update"] == curve[successes.index(max(successes))]["update"]
    assert (out / "best" / str(best["update"])).is_dir()
    shipped = ship_policy(out, tmp_path / "best_policy", best=True)
    card = json.loads((shipped / "card.json").read_text())
    assert card["checkpoint"] == best["update"] and card["best"]["success"] == best["success"]
    _, _, params = load_run(shipped)
    assert len(params) == 2

    archive, members = pack_run(out, tmp_path / "run.tar.gz")
    assert "checkpoints/3" in members and "checkpoints/2" not in members and "tb" not in members
    with pytest.raises(ConfigError, match="already exists"):
        pack_run(out, archive)
    elsewhere = tmp_path / "elsewhere"
    with tarfile.open(archive) as tar:
        tar.extractall(elsewhere, filter="data")
    moved = elsewhere / "run"
    cfg = resumed_config(load_config(moved), out=str(moved), num_timesteps=1024 * 5)
    msgs: list[str] = []
    state, _, rec = train(cfg, resume=True, progress_bar=False, log=msgs.append)
    assert any("budget: 3,072 -> 5,120 agent-steps" in m for m in msgs)
    assert [r["update"] for r in rec] == [4, 5] and int(state.env_steps) == 5120
    again = [
        json.loads(line)["update"] for line in (moved / "progress.jsonl").read_text().splitlines()
    ]
    assert again == [1, 2, 3, 4, 5]


def test_adaptive_learning_rate_follows_rsl_rls_rule():
    """Divided by 1.5 above twice the target, times 1.5 below half of it (KL > 0), within
    [1e-5, 1e-2]: the same sequence as rsl_rl's plain loop."""
    from mjnav.learn.ppo import adapt_learning_rate

    desired = 0.01
    kls = [0.05, 0.03, 0.021, 0.02, 0.012, 0.004, 0.0, 0.001, float("nan"), 1.0, 1e-4]
    lr_plain = lr = 3e-4
    for kl in kls * 20:  # long enough to reach both bounds
        if kl > 2 * desired:
            lr_plain = max(1e-5, lr_plain / 1.5)
        elif desired / 2 > kl > 0:
            lr_plain = min(1e-2, lr_plain * 1.5)
        lr = adapt_learning_rate(jnp.float32(lr), jnp.float32(kl), desired)
        np.testing.assert_allclose(float(lr), lr_plain, rtol=1e-5)
    big = adapt_learning_rate(jnp.float32(1e-2), jnp.float32(0.0001), desired)
    small = adapt_learning_rate(jnp.float32(1e-5), jnp.float32(5.0), desired)
    assert float(big) == pytest.approx(1e-2) and float(small) == pytest.approx(1e-5)


def test_kl_adaptive_step_adapts_the_rate_before_its_adam_step():
    """The minibatch's KL (from the loss at the current weights) sets the rate of the same step:
    Adam's first step moves each weight by the rate, here the adapted one, and the state keeps it."""
    import optax

    from mjnav.learn.ppo import kl_adaptive_update_fn

    def loss(params, kl):
        return jnp.sum((params["w"] - 1.0) ** 2), {"kl_mean": kl}

    opt = optax.inject_hyperparams(optax.adam)(learning_rate=3e-4)
    step = jax.jit(kl_adaptive_update_fn(loss, opt, desired_kl=0.01))
    params = {"w": jnp.zeros(3)}
    state = opt.init(params)
    (_, metrics), new, state = step(params, jnp.float32(0.5), optimizer_state=state)
    np.testing.assert_allclose(np.asarray(new["w"]), 2e-4, rtol=1e-3)  # 3e-4 / 1.5
    assert float(state.hyperparams["learning_rate"]) == pytest.approx(2e-4)
    assert float(metrics["learning_rate"]) == pytest.approx(2e-4)
    (_, metrics), _, state = step(new, jnp.float32(0.01), optimizer_state=state)  # on target
    assert float(state.hyperparams["learning_rate"]) == pytest.approx(2e-4)
