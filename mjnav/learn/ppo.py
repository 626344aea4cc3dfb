"""Multi-agent PPO / A2C on Brax's PPO pieces: the compiled update, no I/O (the loop is ``loop.py``).

``brax.training.agents.ppo.train`` restores only network parameters from a checkpoint, not the optimizer
state, the step count or the RNG, so a run interrupted with ``kill -9`` could not continue exactly. This
module keeps Brax's parts (its PPO networks and loss ``compute_ppo_loss`` with truncation handling, its
``generate_unroll``, ``gradient_update_fn`` and running observation statistics) and builds one jitted
``update(state, env_state) -> (state, env_state, metrics)``: an unroll of ``unroll_length`` steps of
every agent of the :class:`~mjnav.learn.agent_batch.AgentBatchEnv`, timeouts bootstrapped with the value
of the timed-out state (as Brax's ``bootstrap_on_timeout``), normaliser update, then
``num_updates_per_batch`` epochs over shuffled minibatches. The whole :class:`TrainState` (params,
optimizer state, normaliser, agent-step count, RNG) is what :mod:`mjnav.learn.loop` checkpoints.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import weakref
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import acting, gradients
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks

from mjnav.errors import ConfigError, MjnavError
from mjnav.learn.agent_batch import AgentBatchEnv, build_batch_env
from mjnav.learn.config import TrainConfig, ppo_kwargs
from mjnav.learn.networks import default_network_spec, network_factory_from_spec
from mjnav.sim.env import OUTCOME_NAMES, REWARD_TERMS


@flax.struct.dataclass
class TrainState:
    """Everything a resumed run needs besides the configuration."""

    params: ppo_losses.PPONetworkParams
    optimizer_state: optax.OptState
    normalizer_params: running_statistics.RunningStatisticsState
    env_steps: jax.Array
    rng: jax.Array


def _sizes(cfg: TrainConfig, num_envs: int) -> tuple[int, int, int, float]:
    """(minibatches, epochs, sequences per minibatch, clip), from the one Table 1 mapping."""
    kw = ppo_kwargs(cfg, num_envs)
    return (
        kw["num_minibatches"],
        kw["num_updates_per_batch"],
        kw["batch_size"],
        kw["clipping_epsilon"],
    )


def _wmean(x: jax.Array, w: jax.Array) -> jax.Array:
    """The mean of ``x`` over the elements of weight ``w`` (broadcast over trailing axes)."""
    w = w.reshape(w.shape + (1,) * (x.ndim - w.ndim))
    return jnp.sum(x * w) / jnp.maximum(jnp.sum(jnp.broadcast_to(w, x.shape)), 1.0)


def weighted_ppo_loss(
    params: ppo_losses.PPONetworkParams,
    normalizer_params: Any,
    data: Any,
    rng: jax.Array,
    ppo_network: Any,
    entropy_cost: float,
    discounting: float,
    gae_lambda: float,
    clipping_epsilon: float,
    normalize_advantage: bool = True,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Brax's PPO loss (``compute_ppo_loss``: the same GAE, clipped surrogate, value and entropy
    terms, and metrics) with every mean taken over the transitions of weight 1 only.

    The adaptive world mix (:mod:`mjnav.learn.mix`) batches every agent slot of a group, and an
    instance of a smaller world has padded slots: ``data.extras["state_extras"]["weight"]`` is 0
    there, so those slots neither move the gradient nor the advantage's normalisation. With all
    weights 1 this equals Brax's loss.
    """
    dist = ppo_network.parametric_action_distribution
    data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)  # [T, B, ...]
    w = data.extras["state_extras"]["weight"]
    logits = ppo_network.policy_network.apply(normalizer_params, params.policy, data.observation)
    baseline = ppo_network.value_network.apply(normalizer_params, params.value, data.observation)
    last_obs = jax.tree.map(lambda x: x[-1], data.next_observation)
    bootstrap = ppo_network.value_network.apply(normalizer_params, params.value, last_obs)
    truncation = data.extras["state_extras"]["truncation"]
    termination = (1 - data.discount) * (1 - truncation)
    vs, adv = ppo_losses.compute_gae(
        truncation=truncation,
        termination=termination,
        rewards=data.reward,
        values=baseline,
        bootstrap_value=bootstrap,
        lambda_=gae_lambda,
        discount=discounting,
    )
    if normalize_advantage:
        mean = _wmean(adv, w)
        std = jnp.sqrt(_wmean((adv - mean) ** 2, w))
        adv = (adv - mean) / (std + 1e-8)
    log_prob = dist.log_prob(logits, data.extras["policy_extras"]["raw_action"])
    rho = jnp.exp(log_prob - data.extras["policy_extras"]["log_prob"])
    surrogate = jnp.minimum(
        rho * adv, jnp.clip(rho, 1 - clipping_epsilon, 1 + clipping_epsilon) * adv
    )
    policy_loss = -_wmean(surrogate, w)
    v_loss = _wmean((vs - baseline) ** 2, w) * 0.5 * 0.5  # Brax: 0.5 * vf_coefficient 0.5
    entropy = _wmean(dist.entropy(logits, rng), w)
    entropy_loss = entropy_cost * -entropy
    total = policy_loss + v_loss + entropy_loss
    new = dist.create_dist(logits)
    old = dist.create_dist(data.extras["policy_extras"]["distribution_params"])
    return total, {
        "total_loss": total,
        "policy_loss": policy_loss,
        "v_loss": v_loss,
        "entropy_loss": entropy_loss,
        "kl_mean": _wmean(new.kl_divergence(old), w),
        "policy_dist_mean_std": _wmean(new.scale, w),
        "policy_dist_max_std": jnp.max(new.scale),
        "policy_dist_min_std": jnp.min(new.scale),
        "policy_dist_mean_loc": _wmean(new.loc, w),
        "policy_dist_max_loc": jnp.max(new.loc),
        "policy_dist_min_loc": jnp.min(new.loc),
    }


def make_learner(cfg: TrainConfig, env: AgentBatchEnv):
    """The learning half of ``cfg``: (network spec, PPO networks, optimizer, loss_fn, grad_step).

    ``loss_fn(params, normalizer_params, data, key)`` is Brax's PPO loss with Table 1's settings (A2C:
    clipping off); ``grad_step`` is one Adam step on it. Shared by the training update and the tests.
    """
    spec = default_network_spec(
        cfg.num_beams, 4, "continuous", cfg.compute_dtype, lidar_pool=cfg.lidar_pool
    )
    nets = network_factory_from_spec(spec)(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=running_statistics.normalize,
    )
    _, _, _, clip = _sizes(cfg, env.num_envs)
    loss_fn = functools.partial(
        weighted_ppo_loss
        if getattr(env, "mix", "fixed") == "adaptive"
        else ppo_losses.compute_ppo_loss,
        ppo_network=nets,
        entropy_cost=cfg.entropy_cost,
        discounting=cfg.discounting,
        gae_lambda=cfg.gae_lambda,
        clipping_epsilon=clip,
        normalize_advantage=True,
    )
    if cfg.desired_kl is None:
        optimizer = optax.adam(cfg.learning_rate)
        grad_step = gradients.gradient_update_fn(
            loss_fn, optimizer, pmap_axis_name=None, has_aux=True
        )
    else:
        # The learning rate is a value of the optimizer's state, so it can change inside the
        # compiled update and is checkpointed with the moments.
        optimizer = optax.inject_hyperparams(optax.adam)(learning_rate=cfg.learning_rate)
        grad_step = kl_adaptive_update_fn(loss_fn, optimizer, cfg.desired_kl)
    return spec, nets, optimizer, loss_fn, grad_step


# rsl_rl's bounds of the adaptive learning rate, and its factor per minibatch step.
LR_MIN, LR_MAX, LR_FACTOR = 1e-5, 1e-2, 1.5


def adapt_learning_rate(lr: jax.Array, kl: jax.Array, desired_kl: float) -> jax.Array:
    """rsl_rl's ``adaptive`` schedule: ``lr / 1.5`` (not below 1e-5) when ``kl`` exceeds
    ``2 desired_kl``, ``lr x 1.5`` (not above 1e-2) when it is below ``desired_kl / 2`` and
    positive, else ``lr``. A NaN KL leaves the rate as it is."""
    lower = jnp.maximum(LR_MIN, lr / LR_FACTOR)
    higher = jnp.minimum(LR_MAX, lr * LR_FACTOR)
    lr_new = jnp.where(kl > 2.0 * desired_kl, lower, lr)
    lr_new = jnp.where((kl < desired_kl / 2.0) & (kl > 0.0), higher, lr_new)
    return lr_new.astype(jnp.asarray(lr).dtype)


def kl_adaptive_update_fn(loss_fn: Any, optimizer: Any, desired_kl: float):
    """Brax's ``gradient_update_fn`` with the KL-adaptive learning rate: the loss and its gradient
    at the current weights, then the rate adapted to that minibatch's ``kl_mean`` (the KL of the
    collecting policy and the current one, which the loss reports), then the Adam step at the
    adapted rate, as rsl_rl orders it. ``optimizer`` is ``optax.inject_hyperparams(optax.adam)``;
    the metrics gain ``learning_rate`` (the rate of this step)."""
    loss_and_grad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=None, has_aux=True)

    def step(*args, optimizer_state):
        (loss, metrics), grads = loss_and_grad(*args)
        hyper = optimizer_state.hyperparams
        lr = adapt_learning_rate(hyper["learning_rate"], metrics["kl_mean"], desired_kl)
        optimizer_state = optimizer_state._replace(hyperparams={**hyper, "learning_rate": lr})
        updates, optimizer_state = optimizer.update(grads, optimizer_state)
        params = optax.apply_updates(args[0], updates)
        return (loss, {**metrics, "learning_rate": lr}), params, optimizer_state

    return step


# Fields of TrainConfig that do not enter the compiled programs: runs that differ only in these
# (seeds, budgets, output folders, resumes in one process) share one trainer and its compilations.
_NOT_COMPILED = (
    "preset",
    "out",
    "seed",
    "num_timesteps",
    "num_evals",
    "success_target",
    "success_window",
    "init_from",
    "warmup_steps",  # the loop's warm-up length: the warm-up program takes it as an argument
    "mix_floor",  # the adaptive mix's rule runs in the loop, between updates
    "mix_rate",
)
_TRAINERS: collections.OrderedDict[str, tuple] = collections.OrderedDict()
_TRAINER_CACHE_SIZE = 4


def make_trainer(cfg: TrainConfig, env: AgentBatchEnv | None = None):
    """Build (env, spec, networks, init_fn, update_fn) for ``cfg``; both functions are jitted.

    Without ``env`` the result is cached per compiled configuration (see ``_NOT_COMPILED``), so a
    second run in the same process (another seed, a resume) does not compile again.
    """
    if cfg.algo not in ("ppo", "a2c"):
        raise ConfigError("algo", f"{cfg.algo!r} is not trained by this loop (ppo, a2c)")
    if env is None:
        fields = dataclasses.asdict(cfg)
        key = json.dumps(
            {k: v for k, v in fields.items() if k not in _NOT_COMPILED}, sort_keys=True
        )
        if key not in _TRAINERS:
            _TRAINERS[key] = _build_trainer(cfg, build_batch_env(cfg))
            while len(_TRAINERS) > _TRAINER_CACHE_SIZE:
                _TRAINERS.popitem(last=False)
        _TRAINERS.move_to_end(key)
        return _TRAINERS[key]
    return _build_trainer(cfg, env)


@dataclasses.dataclass(frozen=True)
class UpdatePieces:
    """The loop-free pieces of one update and how often each runs, for :mod:`mjnav.eval.cost`.

    XLA's cost analysis counts the body of a loop once, whatever its trip count, so the cost of an
    update is the sum of these pieces, each compiled alone, times the counts below:
    ``unroll_length`` x ``actor_step`` + ``postprocess`` (collect), then ``normalise`` +
    ``epochs`` x (``shuffle`` + ``minibatches`` x ``grad_step``) (learn). The update itself is
    built from the same functions.
    """

    actor_step: Any  # (state, env_state, key) -> (env_state, transition): one step of every agent
    postprocess: Any  # (data [T, N, ...]) -> data [N, T, ...], timeouts bootstrapped
    normalise: Any  # (normalizer_params, observation) -> normalizer_params
    shuffle: Any  # (data, key) -> data [minibatches, per-minibatch, ...]
    grad_step: Any  # (params, normalizer_params, minibatch, key, opt_state) -> (out, params, opt)
    unroll_length: int
    epochs: int
    minibatches: int
    per_minibatch: int


def _agent_step(env, policy, extra_fields: tuple[str, ...]):
    """``(env_state, key) -> (env_state, transition)``: Brax's ``acting.actor_step`` without the
    next observation (see :func:`_unroll`)."""

    def step(env_state, key: jax.Array):
        nstate, transition = acting.actor_step(env, env_state, policy, key, extra_fields)
        return nstate, transition._replace(next_observation=())

    return step


def _unroll(env, env_state, policy, key, length: int, extra_fields: tuple[str, ...]):
    """Brax's ``acting.generate_unroll`` (same steps, same keys) without the stack of next
    observations: the PPO loss reads only the last one (its bootstrap value), which is the final
    state's observation. Storing the whole stack doubled the rollout's largest array."""
    agent_step = _agent_step(env, policy, extra_fields)

    def step(carry, _):
        state, current_key = carry
        current_key, next_key = jax.random.split(current_key)
        nstate, transition = agent_step(state, current_key)
        return (nstate, next_key), transition

    (final, _), data = jax.lax.scan(step, (env_state, key), (), length=length)
    return final, data._replace(next_observation=final.obs[None])


def _warmup_fn(env, policy_of):
    """``warmup(state, env_state, key, steps) -> env_state``: the worlds run ``steps`` steps with
    the state's policy, learning nothing and counting nothing, so the robots' episodes spread over
    their phases (see ``TrainConfig.warmup_steps``)."""

    def warmup(state: TrainState, env_state, key: jax.Array, steps: int):
        step = _agent_step(env, policy_of(state), ())

        def body(carry, k):
            nstate, _ = step(carry, k)
            return nstate, ()

        env_state, _ = jax.lax.scan(body, env_state, jax.random.split(key, steps))
        return env_state

    return warmup


def _build_trainer(cfg: TrainConfig, env: AgentBatchEnv):
    spec, nets, optimizer, _, grad_step = make_learner(cfg, env)
    n_mb, epochs, per_mb, _ = _sizes(cfg, env.num_envs)
    # XLA:CPU runs a loop body several times slower than the same steps written out (the learn
    # half of a 1081-beam update: 17.0 s as loops, 1.9 s unrolled; docs/benchmarks.md), so
    # ``unroll_sgd`` writes the epochs and minibatches out, for a longer compile.
    sgd_unroll = (n_mb, epochs) if cfg.unroll_sgd else (1, 1)
    make_policy = ppo_networks.make_inference_fn(nets, compute_value=True)
    adaptive = getattr(env, "mix", "fixed") == "adaptive"
    extra_fields = ("truncation", "time_out", "outcome", "terms")
    if adaptive:  # each element's weight (0: a padded agent slot) and world
        extra_fields += ("weight", "world")

    def init(rng: jax.Array) -> TrainState:
        k_pol, k_val, rng = jax.random.split(rng, 3)
        params = ppo_losses.PPONetworkParams(
            policy=nets.policy_network.init(k_pol), value=nets.value_network.init(k_val)
        )
        obs_spec = specs.Array((env.observation_size,), jnp.dtype("float32"))
        return TrainState(
            params=params,
            optimizer_state=optimizer.init(params),
            normalizer_params=running_statistics.init_state(obs_spec),
            env_steps=jnp.zeros((), jnp.int64 if jax.config.jax_enable_x64 else jnp.int32),
            rng=rng,
        )

    def policy_of(state: TrainState):
        return make_policy((state.normalizer_params, state.params.policy, state.params.value))

    def actor_step(state: TrainState, env_state, key: jax.Array):
        return _agent_step(env, policy_of(state), extra_fields)(env_state, key)

    def postprocess(data):
        # [T, N, ...] -> [N, T, ...]: one sequence per agent.
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)
        extras = data.extras["state_extras"]
        # Timeouts bootstrap: add gamma * V(s) at the truncated step (Brax's bootstrap_on_timeout).
        value = data.extras["policy_extras"]["value"]
        return data._replace(reward=data.reward + cfg.discounting * extras["time_out"] * value)

    def shuffle(data, key: jax.Array):
        perm = jax.random.permutation(key, env.num_envs)
        return jax.tree.map(lambda x: x[perm].reshape((n_mb, per_mb) + x.shape[1:]), data)

    def sgd_epoch(carry, _, data, normalizer_params):
        opt_state, params, key = carry
        key, k_perm, k_loss = jax.random.split(key, 3)

        def minibatch(carry, mb):
            opt_state, params, k = carry
            k, k_mb = jax.random.split(k)
            (_, metrics), params, opt_state = grad_step(
                params, normalizer_params, mb, k_mb, optimizer_state=opt_state
            )
            return (opt_state, params, k), metrics

        (opt_state, params, _), metrics = jax.lax.scan(
            minibatch, (opt_state, params, k_loss), shuffle(data, k_perm), unroll=sgd_unroll[0]
        )
        return (opt_state, params, key), metrics

    def collect(state: TrainState, env_state):
        """The rollout half of an update: (rng, env_state, data [N, T, ...])."""
        rng, k_unroll, k_sgd = jax.random.split(state.rng, 3)
        env_state, data = _unroll(
            env, env_state, policy_of(state), k_unroll, cfg.unroll_length, extra_fields
        )
        return (rng, k_sgd), env_state, postprocess(data)

    def learn(state: TrainState, keys, data):
        """The learning half of an update: normaliser, epochs of SGD, metrics."""
        rng, k_sgd = keys
        weights = data.extras["state_extras"]["weight"] if adaptive else None
        normalizer_params = running_statistics.update(
            state.normalizer_params, data.observation, weights=weights
        )
        (opt_state, params, _), loss_metrics = jax.lax.scan(
            functools.partial(sgd_epoch, data=data, normalizer_params=normalizer_params),
            (state.optimizer_state, state.params, k_sgd),
            None,
            length=epochs,
            unroll=sgd_unroll[1],
        )
        new_state = TrainState(
            params=params,
            optimizer_state=opt_state,
            normalizer_params=normalizer_params,
            env_steps=state.env_steps + cfg.unroll_length * env.num_envs,
            rng=rng,
        )
        return new_state, _update_metrics(env, data, loss_metrics)

    def update(state: TrainState, env_state):
        keys, env_state, data = collect(state, env_state)
        new_state, metrics = learn(state, keys, data)
        return new_state, env_state, metrics

    # init is jitted too: its outputs are then arrays of the types update returns (the normaliser's
    # python-float std_eps would otherwise become an array after the first update and recompile it).
    jitted = jax.jit(update, donate_argnums=(1,))
    _PARTS[jitted] = (collect, learn)
    _WARMUPS[jitted] = jax.jit(_warmup_fn(env, policy_of), static_argnums=(3,), donate_argnums=(1,))
    _PIECES[jitted] = UpdatePieces(
        actor_step=actor_step,
        postprocess=postprocess,
        normalise=running_statistics.update,
        shuffle=shuffle,
        grad_step=lambda p, n, mb, k, o: grad_step(p, n, mb, k, optimizer_state=o),
        unroll_length=cfg.unroll_length,
        epochs=epochs,
        minibatches=n_mb,
        per_minibatch=per_mb,
    )
    return env, spec, nets, jax.jit(init), jitted


def _update_metrics(env: AgentBatchEnv, data, loss_metrics) -> dict[str, jax.Array]:
    """An update's metrics: losses, outcome rates, per-world goals and ended episodes, rewards;
    with the adaptive mix also each world's share of the agent-steps and its instances."""
    extras = data.extras["state_extras"]
    outcome = extras["outcome"]
    ended = jnp.maximum((outcome > 0).sum(), 1)
    metrics = {f"loss/{k}": v.mean() for k, v in loss_metrics.items()}
    for code, name in OUTCOME_NAMES.items():
        metrics[f"episode/{name}_rate"] = (outcome == code).sum() / ended
    metrics["episode/ended"] = (outcome > 0).sum().astype(jnp.float32)
    if getattr(env, "mix", "fixed") == "adaptive":
        metrics.update(_adaptive_world_metrics(env, data))
    else:
        # Per trained world: goals and ended agent-episodes (the loop pools them for the criterion).
        start = 0
        for slot in env.slots:
            o = outcome[start : start + slot.num_agents]
            start += slot.num_agents
            metrics[f"world/{slot.label}/goals"] = (o == 1).sum().astype(jnp.float32)
            metrics[f"world/{slot.label}/ended"] = (o > 0).sum().astype(jnp.float32)
    if getattr(env, "mix", "fixed") == "adaptive":  # means over live agent slots
        weight = extras["weight"]
        for k in REWARD_TERMS:
            metrics[f"reward/{k}"] = _wmean(extras["terms"][k], weight)
        metrics["reward/total"] = _wmean(data.reward, weight)
        return metrics
    for k in REWARD_TERMS:
        metrics[f"reward/{k}"] = extras["terms"][k].mean()
    metrics["reward/total"] = data.reward.mean()
    return metrics


def _adaptive_world_metrics(env: AgentBatchEnv, data) -> dict[str, jax.Array]:
    """Per world of the adaptive mix: goals, ended episodes, share of the update's live
    agent-steps and instances (each element's world is in the data, as its assignment moves)."""
    extras = data.extras["state_extras"]
    world, outcome, weight = extras["world"], extras["outcome"], extras["weight"]
    live = jnp.maximum(weight.sum(), 1.0)
    metrics = {"mix/live_fraction": weight.mean()}
    for k, slot in enumerate(env.slots):
        here = world == k
        metrics[f"world/{slot.label}/goals"] = ((outcome == 1) & here).sum().astype(jnp.float32)
        metrics[f"world/{slot.label}/ended"] = ((outcome > 0) & here).sum().astype(jnp.float32)
        metrics[f"world/{slot.label}/share"] = (weight * here).sum() / live
        # Agent slots of world k at the unroll's first step, over its agents: its instances.
        metrics[f"world/{slot.label}/instances"] = (here[:, 0].sum() / slot.env.num_agents).astype(
            jnp.float32
        )
    return metrics


# The two halves of each built update (rollout, learning), for profiling, and its loop-free pieces
# for the cost analysis; weak keys, so an update dropped from the trainer cache takes its entries
# with it (ids of freed functions are reused).
_PARTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_PIECES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_WARMUPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def update_warmup(update: Any) -> Any:
    """The jitted ``warmup(state, env_state, key, steps) -> env_state`` of an update made by
    :func:`make_trainer`: the worlds stepped with the state's policy, nothing learned."""
    try:
        return _WARMUPS[update]
    except (KeyError, TypeError):
        raise MjnavError("update_warmup: not an update made by make_trainer") from None


def update_pieces(update: Any) -> UpdatePieces:
    """The :class:`UpdatePieces` of an update made by :func:`make_trainer` (not jitted)."""
    try:
        return _PIECES[update]
    except (KeyError, TypeError):
        raise MjnavError("update_pieces: not an update made by make_trainer") from None


def update_parts(update: Any) -> tuple[Any, Any]:
    """``(collect, learn)`` of an update made by :func:`make_trainer`, jitted, for timing them
    apart: ``collect(state, env_state) -> (keys, env_state, data)`` is the rollout (environment
    steps and policy inference), ``learn(state, keys, data) -> (state, metrics)`` the normaliser
    update and the epochs of SGD. ``update`` is ``learn`` after ``collect``."""
    try:
        collect, learn = _PARTS[update]
    except (KeyError, TypeError):
        raise MjnavError("update_parts: not an update made by make_trainer") from None
    return jax.jit(collect), jax.jit(learn)


def _batch_devices(devices=None) -> list[Any]:
    """The devices the batch spreads over: this process's, or under ``jax.distributed`` with
    several processes ``jax.devices()`` of all of them."""
    return list(devices or (jax.devices() if jax.process_count() > 1 else jax.local_devices()))


def _batch_shardings(devices: list[Any], tree: Any) -> tuple[Any, Any]:
    """The sharding of each leaf of ``tree`` (arrays or shapes) over ``devices``: split along its
    leading axis (agents, or world instances inside each world slot), and whole (replicated)
    where that axis does not divide. Returns ``(shardings, whole)``."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    k = len(devices)
    mesh = Mesh(np.asarray(devices), ("batch",))
    split, whole = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())
    # Empty leaves (MJX's unused tensor, equality and constraint fields, [W, 0, ...]) stay whole:
    # the update returns them replicated, and a sharded input would make its second call compile
    # the whole update again for those input shardings.
    rule = lambda x: split if x.size and x.shape[0] % k == 0 else whole  # noqa: E731
    return jax.tree.map(rule, tree), whole


def reset_over_devices(env: AgentBatchEnv, keys: jax.Array, devices=None) -> Any:
    """``env.reset(keys)`` computed already spread over the devices :func:`shard_over_devices`
    uses: each device (and so each process of a ``jax.distributed`` run) computes and holds only
    its own share of the worlds, instead of every process resetting the whole global batch and
    keeping a slice of it. On one device, the plain jitted reset.

    Raises:
      ConfigError: the batch does not divide over the processes or devices.
    """
    devices = _batch_devices(devices)
    if len(devices) == 1:
        return jax.jit(env.reset)(keys)
    _check_split(env, jax.process_count(), "processes")
    _check_split(env, len(devices), "devices")
    reset, keys = _partitioned_reset(env, keys, devices)
    return reset(keys)


def _partitioned_reset(env: AgentBatchEnv, keys: jax.Array, devices: list[Any]) -> tuple[Any, Any]:
    """The reset jitted with its output spread over ``devices`` (XLA then partitions the work
    itself: each device computes its slice), and ``keys`` placed whole as its input."""
    shardings, whole = _batch_shardings(devices, jax.eval_shape(env.reset, keys))
    put = jax.device_put if jax.process_count() == 1 else _put_global
    # The keys are small and the same in every process; the partitioned reset slices them.
    return jax.jit(env.reset, out_shardings=shardings), put(keys, whole)


def shard_over_devices(state: TrainState, env_state: Any, env: AgentBatchEnv, devices=None):
    """Spread the agent batch over every device (data parallel); replicate the train state.

    The devices are those of this process, or, under ``jax.distributed`` with several processes,
    ``jax.devices()`` of all of them: each process then holds only its share of the agents. An
    ``env_state`` from :func:`reset_over_devices` is already spread and stays where it is (each
    process computed only its share); one computed whole is sliced (every process computes the
    same reset and keeps its own slices). The environment state is sharded along its leading axis
    (agents, or world instances inside each world slot) and the jitted update is partitioned by
    XLA accordingly, so one program runs on 1 or k devices and a checkpoint (replicated state)
    resumes on any count. Returns ``(state, env_state, k)``.

    Raises:
      ConfigError: the agents, or some world's instance count, do not divide by the process or
        device count.
    """
    processes = jax.process_count()
    devices = _batch_devices(devices)
    k = len(devices)
    _check_split(env, processes, "processes")
    _check_split(env, k, "devices")
    if k == 1:
        return state, env_state, 1
    shardings, whole = _batch_shardings(devices, env_state)
    put = jax.device_put if processes == 1 else _put_global

    def place(x: Any, sharding: Any) -> Any:
        if isinstance(x, jax.Array) and x.sharding == sharding:
            return x  # placed already (reset_over_devices)
        return put(x, sharding)

    env_state = jax.tree.map(place, env_state, shardings)
    state = jax.tree.map(lambda x: put(x, whole), state)
    if processes > 1:
        from jax.experimental import multihost_utils

        # Every process must start from the same weights (the same checkpoint, seed and config).
        multihost_utils.assert_equal(_fingerprint(state), "processes start from different states")
    return state, env_state, k


def _check_split(env: AgentBatchEnv, k: int, what: str) -> None:
    """Refuse a batch that ``k`` processes or devices cannot share evenly."""
    if k == 1:
        return
    if env.num_envs % k:
        raise ConfigError("worlds", f"{env.num_envs} agents do not divide over {k} {what}")
    for slot in env.slots:
        if slot.num_worlds % k:
            raise ConfigError(
                "worlds", f"{slot.label}: {slot.num_worlds} instances do not divide over {k} {what}"
            )


def _put_global(x: Any, sharding: Any) -> jax.Array:
    """``x`` (the same value in every process) as a global array: each process supplies only the
    slices its own devices hold."""
    host = np.asarray(x)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def _fingerprint(state: TrainState) -> np.ndarray:
    """A small summary of ``state`` (step, and each leaf's sum) to compare across processes."""
    leaves = [np.asarray(x.addressable_data(0), np.float64) for x in jax.tree.leaves(state)]
    # float32: what the cross-process comparison carries without 64-bit types enabled.
    return np.asarray([float(np.sum(x)) for x in leaves], np.float32)


__all__ = [
    "TrainState",
    "UpdatePieces",
    "adapt_learning_rate",
    "kl_adaptive_update_fn",
    "make_learner",
    "make_trainer",
    "reset_over_devices",
    "shard_over_devices",
    "update_parts",
    "update_pieces",
    "update_warmup",
    "weighted_ppo_loss",
]
