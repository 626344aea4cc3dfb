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
    optimizer = optax.adam(cfg.learning_rate)
    _, _, _, clip = _sizes(cfg, env.num_envs)
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=nets,
        entropy_cost=cfg.entropy_cost,
        discounting=cfg.discounting,
        gae_lambda=cfg.gae_lambda,
        clipping_epsilon=clip,
        normalize_advantage=True,
    )
    grad_step = gradients.gradient_update_fn(loss_fn, optimizer, pmap_axis_name=None, has_aux=True)
    return spec, nets, optimizer, loss_fn, grad_step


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


def _build_trainer(cfg: TrainConfig, env: AgentBatchEnv):
    spec, nets, optimizer, _, grad_step = make_learner(cfg, env)
    n_mb, epochs, per_mb, _ = _sizes(cfg, env.num_envs)
    make_policy = ppo_networks.make_inference_fn(nets, compute_value=True)
    extra_fields = ("truncation", "time_out", "outcome", "terms")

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
            minibatch, (opt_state, params, k_loss), shuffle(data, k_perm)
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
        normalizer_params = running_statistics.update(state.normalizer_params, data.observation)
        (opt_state, params, _), loss_metrics = jax.lax.scan(
            functools.partial(sgd_epoch, data=data, normalizer_params=normalizer_params),
            (state.optimizer_state, state.params, k_sgd),
            None,
            length=epochs,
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
    """An update's metrics: losses, outcome rates, per-world goals and ended episodes, rewards."""
    extras = data.extras["state_extras"]
    outcome = extras["outcome"]
    ended = jnp.maximum((outcome > 0).sum(), 1)
    metrics = {f"loss/{k}": v.mean() for k, v in loss_metrics.items()}
    for code, name in OUTCOME_NAMES.items():
        metrics[f"episode/{name}_rate"] = (outcome == code).sum() / ended
    metrics["episode/ended"] = (outcome > 0).sum().astype(jnp.float32)
    # Per trained world: goals and ended agent-episodes (the loop pools them for the criterion).
    start = 0
    for slot in env.slots:
        o = outcome[start : start + slot.num_agents]
        start += slot.num_agents
        metrics[f"world/{slot.label}/goals"] = (o == 1).sum().astype(jnp.float32)
        metrics[f"world/{slot.label}/ended"] = (o > 0).sum().astype(jnp.float32)
    for k in REWARD_TERMS:
        metrics[f"reward/{k}"] = extras["terms"][k].mean()
    metrics["reward/total"] = data.reward.mean()
    return metrics


# The two halves of each built update (rollout, learning), for profiling, and its loop-free pieces
# for the cost analysis; weak keys, so an update dropped from the trainer cache takes its entries
# with it (ids of freed functions are reused).
_PARTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_PIECES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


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


def shard_over_devices(state: TrainState, env_state: Any, env: AgentBatchEnv, devices=None):
    """Spread the agent batch over every device (data parallel); replicate the train state.

    The devices are those of this process, or, under ``jax.distributed`` with several processes,
    ``jax.devices()`` of all of them: each process then holds only its share of the agents (every
    process computes the same reset and state; each keeps its own slices). The environment state
    is sharded along its leading axis (agents, or world instances inside each world slot) and the
    jitted update is partitioned by XLA accordingly, so one program runs on 1 or k devices and a
    checkpoint (replicated state) resumes on any count. Returns ``(state, env_state, k)``.

    Raises:
      ConfigError: the agents, or some world's instance count, do not divide by the process or
        device count.
    """
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    processes = jax.process_count()
    devices = list(devices or (jax.devices() if processes > 1 else jax.local_devices()))
    k = len(devices)
    _check_split(env, processes, "processes")
    _check_split(env, k, "devices")
    if k == 1:
        return state, env_state, 1
    mesh = Mesh(np.asarray(devices), ("batch",))
    split, whole = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())
    # Empty leaves (MJX's unused tensor, equality and constraint fields, [W, 0, ...]) stay whole:
    # the update returns them replicated, and a sharded input would make its second call compile
    # the whole update again for those input shardings.
    put = jax.device_put if processes == 1 else _put_global
    env_state = jax.tree.map(
        lambda x: put(x, split if x.size and x.shape[0] % k == 0 else whole), env_state
    )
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
    "make_learner",
    "make_trainer",
    "shard_over_devices",
    "update_parts",
    "update_pieces",
]
