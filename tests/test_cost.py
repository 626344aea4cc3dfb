"""The cost analysis of an update (mjnav.eval.cost) and the rollout that keeps one next observation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjnav.learn.config import make_config

TINY = dict(worlds=("tube:2:4",), num_beams=32, unroll_length=4, minibatch_size=16, out="")


def _scan_of_matmuls(x: jax.Array, n: int) -> jax.Array:
    return jax.lax.scan(lambda c, _: (jnp.tanh(c @ c), None), x, None, length=n)[0]


def test_loops_are_counted_once_unless_unrolled():
    from mjnav.eval.cost import compiled_cost

    x = jax.ShapeDtypeStruct((64, 64), jnp.float32)
    one = 2 * 64**3  # one 64 x 64 matmul
    rolled = compiled_cost(lambda a: _scan_of_matmuls(a, 10), x, unroll=False)
    unrolled = compiled_cost(lambda a: _scan_of_matmuls(a, 10), x)
    # XLA's analysis counts a loop body once: the reason the update is costed piece by piece.
    assert rolled["flops"] == pytest.approx(one, rel=0.05) and rolled["loops_left"] == 1
    assert unrolled["flops"] == pytest.approx(10 * one, rel=0.05) and unrolled["loops_left"] == 0
    assert jax.lax.scan is not None and "full_scan" not in repr(jax.lax.scan)  # patch undone


def _network_flops(cfg) -> float:
    """Multiply-adds x 2 of one forward pass of the paper's torso at ``cfg.num_beams`` (by hand)."""
    beams, frames = cfg.num_beams, 4
    c1 = (beams - 7) // 3 + 1
    c2 = (c1 - 5) // 2 + 1
    macs = c1 * 16 * 7 * frames + c2 * 32 * 5 * 16 + c2 * 32 * 256
    macs += 2 * frames * 32 + frames * 16 + 2 * frames * 32 + (256 + 80) * 384
    return 2.0 * macs


def test_update_cost_counts_every_minibatch_and_epoch():
    from mjnav.eval.cost import format_cost_report, update_cost

    cfg = make_config("smoke", **TINY)
    last = update_cost(cfg)
    pieces = last["pieces"]
    assert pieces["grad_step"]["count"] == cfg.num_updates_per_batch * last["minibatches_per_epoch"]
    assert pieces["actor_step"]["count"] == cfg.unroll_length
    assert pieces["actor_step"]["loops_left"] == 0  # the lidar's and the substeps' loops unrolled
    # Learning: each epoch runs both networks forward and back (about 3 forward passes) on every
    # agent-step; the heads and the optimiser add a little.
    per_step = _network_flops(cfg) * 2 * 3 * cfg.num_updates_per_batch
    assert last["halves"]["learn"]["flops_per_agent_step"] == pytest.approx(per_step, rel=0.25)
    # Brax's stack of every next observation costs bytes; the update keeps only the last one.
    from mjnav.eval.cost import _piece_shapes, compiled_cost
    from mjnav.learn.ppo import make_trainer, update_pieces

    env, _, _, init, update = make_trainer(cfg)
    pieces = update_pieces(update)
    moved = {}
    for kept in ("last", "all"):
        s = _piece_shapes(pieces, init, env, kept)
        moved[kept] = sum(
            compiled_cost(f, *args)["bytes"]
            for f, args in (
                (pieces.postprocess, (s["data_t"],)),
                (pieces.shuffle, (s["data"], s["key"])),
            )
        )
    assert moved["all"] > moved["last"]
    report = format_cost_report(last)
    assert "MFLOP" in report and report.splitlines()[-1].startswith("{")


def both_unrolls(cfg):
    """``(env, nets, state, ((final, data), (final_b, data_b)))``: the trainer of ``cfg`` at its
    initial weights, and one batch of its worlds from the update's rollout and from Brax's
    ``generate_unroll``, in one jitted program (test_ppo's A2C test learns on Brax's batch: for
    the smoke preset's worlds the two tests share the program through the compile cache)."""
    from brax.training import acting
    from brax.training.agents.ppo import networks as ppo_networks

    from mjnav.learn.ppo import _unroll, make_trainer

    env, _, nets, init, _ = make_trainer(cfg)
    state = init(jax.random.PRNGKey(0))
    policy = ppo_networks.make_inference_fn(nets, compute_value=True)(
        (state.normalizer_params, state.params.policy, state.params.value)
    )
    fields = ("truncation", "time_out", "outcome", "terms")

    def both(key):
        env_state = env.reset(jax.random.split(key, env.num_envs))
        k = jax.random.PRNGKey(5)
        ours = _unroll(env, env_state, policy, k, cfg.unroll_length, fields)
        theirs = acting.generate_unroll(env, env_state, policy, k, cfg.unroll_length, fields)
        return ours, theirs

    return env, nets, state, jax.jit(both)(jax.random.PRNGKey(1))


def test_unroll_equals_brax_generate_unroll():
    """The update's rollout is Brax's, step for step, without the stack of next observations."""
    _, _, _, ((final, data), (final_b, data_b)) = both_unrolls(make_config("smoke", out=""))
    np.testing.assert_array_equal(data.observation, data_b.observation)
    np.testing.assert_array_equal(data.reward, data_b.reward)
    np.testing.assert_array_equal(data.action, data_b.action)
    np.testing.assert_array_equal(final.obs, final_b.obs)
    assert data.next_observation.shape == (1,) + data_b.next_observation.shape[1:]
    np.testing.assert_array_equal(data.next_observation[0], data_b.next_observation[-1])


def test_bench_train_cost_refuses_bad_input_like_train(capsys):
    from mjnav.cli.main import main

    assert main(["bench-train", "--cost", "--preset", "nope"]) == 2
    err = capsys.readouterr().err
    assert "preset" in err and "Traceback" not in err
    assert main(["bench-train", "--cost", "--preset", "smoke", "--set", "lidar_pool=0"]) == 2
    assert "lidar_pool" in capsys.readouterr().err
