"""GAE (mjnav.gae) against a plain Python loop and against brax's compute_gae."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses
from gae_oracle import compute_gae

GAMMA, LAMBDA = 0.99, 0.95


def _reference(
    rewards: np.ndarray,
    values: np.ndarray,
    bootstrap: np.ndarray,
    discount: np.ndarray,
    truncation: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Textbook GAE per element, written as the episode rules say, one scalar at a time.

    * terminal step (done, not truncated): delta = r - V(s), nothing flows back into it;
    * truncated step (timeout): its transition's next obs is a reset obs, so it is skipped:
      advantage 0, target V(s); the step before bootstraps from V(s) of the truncated step;
    * otherwise delta = r + gamma V(s') - V(s), A = delta + gamma lambda A'.
    """
    T = rewards.shape[0]
    flat = lambda x: x.reshape(T, -1)  # noqa: E731
    r, v, d, tr = flat(rewards), flat(values), flat(discount), flat(truncation)
    boot = bootstrap.reshape(-1)
    adv = np.zeros_like(r)
    for b in range(r.shape[1]):
        next_adv = 0.0
        for t in reversed(range(T)):
            next_value = v[t + 1, b] if t + 1 < T else boot[b]
            if tr[t, b] == 1.0:
                adv[t, b] = 0.0
                next_adv = 0.0  # nothing crosses the episode boundary
                continue
            terminal = d[t, b] == 0.0
            if terminal:
                delta = r[t, b] - v[t, b]
                adv[t, b] = delta
            else:
                delta = r[t, b] + gamma * next_value - v[t, b]
                adv[t, b] = delta + gamma * lam * next_adv
            next_adv = adv[t, b]
    return (adv + v).reshape(rewards.shape), adv.reshape(rewards.shape)


def _rollout(seed: int, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Random rollout with per-element terminals and timeouts (timeouts are also dones)."""
    rng = np.random.default_rng(seed)
    done = rng.random(shape) < 0.15
    truncation = done & (rng.random(shape) < 0.4)
    return {
        "rewards": rng.normal(size=shape).astype(np.float32),
        "values": rng.normal(size=shape).astype(np.float32),
        "bootstrap_value": rng.normal(size=shape[1:]).astype(np.float32),
        "discount": (1.0 - done).astype(np.float32),
        "truncation": truncation.astype(np.float32),
    }


@pytest.mark.parametrize("shape", [(16, 8), (12, 3, 4)])
@pytest.mark.parametrize("lam", [LAMBDA, 0.0, 1.0])
def test_matches_python_loop(shape: tuple[int, ...], lam: float) -> None:
    data = _rollout(0, shape)
    vs, adv = jax.jit(compute_gae, static_argnames=("gamma", "lambda_", "advantage"))(
        **data, gamma=GAMMA, lambda_=lam
    )
    ref_vs, ref_adv = _reference(
        data["rewards"],
        data["values"],
        data["bootstrap_value"],
        data["discount"],
        data["truncation"],
        GAMMA,
        lam,
    )
    assert vs.shape == shape and adv.shape == shape
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vs, ref_vs, rtol=1e-5, atol=1e-5)
    # Timeouts carry no advantage; terminals have the one-step advantage.
    trunc = data["truncation"] == 1
    np.testing.assert_array_equal(np.asarray(adv)[trunc], 0.0)
    terminal = (data["discount"] == 0) & ~trunc
    np.testing.assert_allclose(
        np.asarray(adv)[terminal],
        (data["rewards"] - data["values"])[terminal],
        rtol=1e-5,
        atol=1e-6,
    )


@pytest.mark.parametrize("lam", [LAMBDA, 1.0])
def test_same_targets_as_brax(lam: float) -> None:
    """vs equal brax's; advantage="brax" equals brax's advantages; both kinds agree at lambda 1."""
    data = _rollout(1, (20, 6))
    termination = (1.0 - data["discount"]) * (1.0 - data["truncation"])
    brax_vs, brax_adv = brax_losses.compute_gae(
        truncation=jnp.asarray(data["truncation"]),
        termination=jnp.asarray(termination),
        rewards=jnp.asarray(data["rewards"]),
        values=jnp.asarray(data["values"]),
        bootstrap_value=jnp.asarray(data["bootstrap_value"]),
        lambda_=lam,
        discount=GAMMA,
    )
    vs, adv_gae = compute_gae(**data, gamma=GAMMA, lambda_=lam)
    _, adv_brax = compute_gae(**data, gamma=GAMMA, lambda_=lam, advantage="brax")
    np.testing.assert_allclose(vs, brax_vs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(adv_brax, brax_adv, rtol=1e-5, atol=1e-5)
    if lam == 1.0:
        np.testing.assert_allclose(adv_gae, brax_adv, rtol=1e-5, atol=1e-5)
    else:
        assert not np.allclose(adv_gae, brax_adv)


def test_no_boundaries_is_discounted_lambda_return() -> None:
    """Without dones, lambda=1 targets are plain bootstrapped discounted returns."""
    T = 10
    rewards = np.arange(1, T + 1, dtype=np.float32)[:, None]
    values = np.zeros((T, 1), np.float32)
    boot = np.array([5.0], np.float32)
    ones, zeros = np.ones((T, 1), np.float32), np.zeros((T, 1), np.float32)
    vs, adv = compute_gae(rewards, values, boot, ones, zeros, gamma=0.9, lambda_=1.0)
    expected = np.zeros(T)
    g = 5.0
    for t in reversed(range(T)):
        g = rewards[t, 0] + 0.9 * g
        expected[t] = g
    np.testing.assert_allclose(vs[:, 0], expected, rtol=1e-5)
    np.testing.assert_allclose(adv[:, 0], expected, rtol=1e-5)


def test_rejects_unknown_advantage_kind() -> None:
    data = _rollout(2, (4, 2))
    with pytest.raises(ValueError, match="advantage"):
        compute_gae(**data, gamma=GAMMA, lambda_=LAMBDA, advantage="td")  # type: ignore[arg-type]
