"""Double DQN (van Hasselt et al. 2016) with the paper's Q-network, as pure jittable functions.

Paper hyperparameters (Table 1): Adam, learning rate 5e-5, gamma 0.95, batch 64, target network
copied every 250 gradient steps. The loss is the Huber loss of the TD error (as in DQN). The
Q-network is :func:`mjnav.learn.networks.make_q_network`: the paper's torso + Dense(num_actions).

The trainer drives a *batched* brax-style environment: ``env.reset(rng)`` takes one PRNG key and
returns a state with ``obs [*batch, obs_size]`` (``[A]`` agents of one ``NavEnv`` or, wrapped,
``[W, A]``); ``env.step(state, action)`` takes int32 action indices ``[*batch]`` (the env maps
index -> (v, omega)) and returns per-element ``reward``, ``done`` and ``info['truncation']``
``[*batch]`` (truncation 1 where ``done`` came from a time limit). The env resets finished
elements itself (``NavEnv``'s per-agent restart, or brax ``AutoResetWrapper`` semantics), so
after a ``done`` the returned ``obs`` is already the first observation of the next episode.
Internally everything is flattened to ``B = prod(batch)`` transitions per step.

Episode ends in the replay buffer:

* terminal (``done`` and not truncated): stored with ``discount = 0``, the target is ``r``;
* timeout: the stored ``next_obs`` would be the reset observation, which is not the successor of
  the timed-out state. By default such a transition gets ``weight = 0`` (it never enters the
  loss) - the same choice brax's ``compute_gae`` makes - and the *previous* transition, whose
  ``next_obs`` is the last real state and whose ``discount`` is 1, bootstraps from
  ``max_a Q(s_T, a)``. If the env stores the real pre-reset observation in
  ``state.info[config.final_obs_key]``, that observation is used instead and the timeout
  transition is kept with ``discount = 1`` (it bootstraps from it).
* ``config.ignore_key`` (e.g. ``NavEnv``'s ``"parked"``) gives ``weight = 0`` to elements that
  did not really act.

All state lives in :class:`TrainState` (a pytree; the config is a static field), so
:func:`update`, :func:`buffer_add`, :func:`buffer_sample` and :func:`act` jit and scan.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import flax
import jax
import jax.numpy as jnp
import optax
from brax.training import networks as brax_networks
from brax.training import types
from brax.training.acme import running_statistics, specs

from mjnav.errors import ConfigError
from mjnav.learn import networks

Params = Any
Metrics = dict[str, jax.Array]
ProgressFn = Callable[[int, dict[str, float]], None]


@dataclasses.dataclass(frozen=True)
class DDQNConfig:
    """Double DQN hyperparameters (frozen and hashable: it is a static field of the state).

    Attributes:
        num_beams: lidar beams per frame of the observation.
        frames: stacked frames of the observation.
        num_actions: number of discrete actions (the paper's 10).
        learning_rate: Adam learning rate (paper: 5e-5).
        gamma: discount factor (paper: 0.95).
        batch_size: transitions per gradient step (paper: 64).
        target_update_period: gradient steps between copies of the online parameters into the
            target network (paper: 250).
        huber_delta: Huber loss threshold on the TD error.
        max_grad_norm: global-norm gradient clipping; None (the paper's setting) disables it.
        buffer_size: replay capacity in transitions. Memory is about
            ``2 * buffer_size * obs_size * itemsize`` bytes (obs and next_obs are both kept:
            with auto-reset envs the successor of a final step is not the next stored obs).
        buffer_dtype: ``"float32"`` or ``"float16"`` storage of observations (float16 halves
            the buffer; lidar ranges keep ~1.6 cm resolution up to 32 m).
        min_replay_size: transitions in the buffer before learning starts (>= batch_size).
        epsilon_start: exploration rate at the first step.
        epsilon_end: exploration rate after the decay.
        epsilon_decay_steps: transitions (agent-steps, summed over the batch) over which epsilon
            falls linearly from ``epsilon_start`` to ``epsilon_end``.
        updates_per_step: gradient steps per batched env step (each step adds B transitions).
        num_timesteps: total transitions (agent-steps over the batch) to train for, as brax's
            ``num_timesteps``; rounded up to whole logging chunks.
        steps_per_log: batched env steps per jitted chunk; ``progress_fn`` runs after each.
        normalize_observations: keep brax running statistics of observations and feed the
            normalised vector to the Q-network (stored observations stay raw).
        final_obs_key: optional ``state.info`` key where the env stores the pre-reset
            observation of finished elements; None means timeouts are masked (see module doc).
        ignore_key: optional ``state.info`` key of a per-element flag, read from the state the
            action was taken in, marking elements whose transitions must not be learned from
            (``NavEnv``'s ``"parked"`` agents, which found no free start node and stand still).
        kernel_init: initialiser family of the Q-network (see ``mjnav.learn.networks``).
    """

    num_beams: int = 1081
    frames: int = 4
    num_actions: int = 10
    learning_rate: float = 5e-5
    gamma: float = 0.95
    batch_size: int = 64
    target_update_period: int = 250
    huber_delta: float = 1.0
    max_grad_norm: float | None = None
    buffer_size: int = 100_000
    buffer_dtype: str = "float32"
    min_replay_size: int = 1_000
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_decay_steps: int = 250_000
    updates_per_step: int = 1
    num_timesteps: int = 1_000_000
    steps_per_log: int = 1_000
    normalize_observations: bool = False
    final_obs_key: str | None = None
    ignore_key: str | None = None
    kernel_init: str = "orthogonal"

    def __post_init__(self) -> None:
        """Rejects values that would silently break training."""
        positive = (
            "num_beams",
            "frames",
            "batch_size",
            "target_update_period",
            "buffer_size",
            "updates_per_step",
            "steps_per_log",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(f"ddqn.{name}", f"must be >= 1, got {getattr(self, name)}")
        if self.num_actions < 2:
            raise ConfigError("ddqn.num_actions", f"must be >= 2, got {self.num_actions}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError("ddqn.gamma", f"must be in [0, 1], got {self.gamma}")
        if not self.batch_size <= self.min_replay_size <= self.buffer_size:
            raise ConfigError(
                "ddqn.min_replay_size",
                f"need batch_size ({self.batch_size}) <= min_replay_size "
                f"({self.min_replay_size}) <= buffer_size ({self.buffer_size})",
            )
        for name in ("epsilon_start", "epsilon_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"ddqn.{name}", f"must be in [0, 1], got {getattr(self, name)}")
        if self.buffer_dtype not in ("float32", "float16"):
            raise ConfigError(
                "ddqn.buffer_dtype", f"must be float32 or float16, got {self.buffer_dtype!r}"
            )

    @property
    def obs_size(self) -> int:
        """Flat observation length implied by ``num_beams`` and ``frames``."""
        return networks.observation_size_for(self.num_beams, self.frames)


@flax.struct.dataclass
class Transition:
    """A batch of transitions ``[N, ...]`` (leading axis N).

    Attributes:
        obs: observation acted on.
        action: int32 action index.
        reward: reward of the step.
        discount: 0 at a true terminal, else 1 (gamma is applied in the loss).
        next_obs: successor observation (ignored where ``discount == 0``).
        weight: 1 for transitions that enter the loss; 0 for masked timeouts.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    next_obs: jax.Array
    weight: jax.Array


@flax.struct.dataclass
class ReplayBuffer:
    """Uniform circular replay buffer held in device arrays.

    Attributes:
        data: ``Transition`` of arrays with leading axis ``capacity``.
        insert_pos: next slot to write (int32 scalar).
        size: number of valid slots (int32 scalar, saturates at capacity).
    """

    data: Transition
    insert_pos: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        """Number of slots (static)."""
        return int(self.data.reward.shape[0])


@flax.struct.dataclass
class TrainState:
    """Everything DDQN training carries between steps.

    Attributes:
        params: online Q-network parameters.
        target_params: target Q-network parameters (copied every ``target_update_period``).
        opt_state: Adam state of the online parameters.
        normalizer_params: brax running observation statistics (unused unless
            ``config.normalize_observations``).
        buffer: the replay buffer.
        env_steps: transitions collected so far (int32: fine up to 2.1e9 transitions).
        grad_steps: gradient steps taken so far (int32).
        config: the hyperparameters (static, not traced).
    """

    params: Params
    target_params: Params
    opt_state: optax.OptState
    normalizer_params: running_statistics.RunningStatisticsState
    buffer: ReplayBuffer
    env_steps: jax.Array
    grad_steps: jax.Array
    config: DDQNConfig = flax.struct.field(pytree_node=False)


def _preprocess_fn(config: DDQNConfig) -> types.PreprocessObservationFn:
    """brax's normaliser or the identity, as the config asks."""
    if config.normalize_observations:
        return running_statistics.normalize
    return types.identity_observation_preprocessor


def make_network(config: DDQNConfig) -> brax_networks.FeedForwardNetwork:
    """The Q-network the config describes; ``apply(normalizer_params, params, obs)``."""
    return networks.make_q_network(
        config.num_beams,
        config.frames,
        config.num_actions,
        preprocess_observations_fn=_preprocess_fn(config),
        kernel_init=config.kernel_init,
    )


def _optimizer(config: DDQNConfig) -> optax.GradientTransformation:
    """Adam (paper), optionally behind global-norm clipping."""
    adam = optax.adam(config.learning_rate)
    if config.max_grad_norm is None:
        return adam
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)


def buffer_init(capacity: int, obs_size: int, dtype: str = "float32") -> ReplayBuffer:
    """An empty buffer of ``capacity`` transitions of ``obs_size`` observations."""
    obs = jnp.zeros((capacity, obs_size), jnp.dtype(dtype))
    zeros = jnp.zeros((capacity,), jnp.float32)
    data = Transition(
        obs=obs,
        action=jnp.zeros((capacity,), jnp.int32),
        reward=zeros,
        discount=zeros,
        next_obs=obs,
        weight=zeros,
    )
    return ReplayBuffer(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0))


def buffer_add(buffer: ReplayBuffer, transitions: Transition) -> ReplayBuffer:
    """Writes a batch of ``N <= capacity`` transitions, overwriting the oldest when full."""
    capacity = buffer.capacity
    n = int(transitions.reward.shape[0])
    if n > capacity:
        raise ConfigError("ddqn.buffer_size", f"{capacity} is smaller than one env batch ({n})")
    idx = (buffer.insert_pos + jnp.arange(n, dtype=jnp.int32)) % capacity
    data = jax.tree_util.tree_map(
        lambda store, new: store.at[idx].set(new.astype(store.dtype)), buffer.data, transitions
    )
    return ReplayBuffer(
        data=data,
        insert_pos=(buffer.insert_pos + n) % capacity,
        size=jnp.minimum(buffer.size + n, capacity).astype(jnp.int32),
    )


def buffer_sample(buffer: ReplayBuffer, rng: jax.Array, batch_size: int) -> Transition:
    """Uniformly samples ``batch_size`` stored transitions (with replacement), as float32 obs.

    The buffer must hold at least one transition; training only samples once it holds
    ``min_replay_size``.
    """
    idx = jax.random.randint(rng, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    batch = jax.tree_util.tree_map(lambda x: x[idx], buffer.data)
    return batch.replace(
        obs=batch.obs.astype(jnp.float32), next_obs=batch.next_obs.astype(jnp.float32)
    )


def init(rng: jax.Array, obs_size: int, config: DDQNConfig) -> TrainState:
    """Fresh online/target parameters (equal at start), Adam state and an empty buffer.

    Raises:
        ConfigError: ``obs_size`` does not match ``config.num_beams``/``config.frames``.
    """
    if obs_size != config.obs_size:
        raise ConfigError(
            "ddqn",
            f"observation size {obs_size} does not match num_beams={config.num_beams}, "
            f"frames={config.frames} (expected {config.obs_size})",
        )
    params = make_network(config).init(rng)
    return TrainState(
        params=params,
        target_params=params,
        opt_state=_optimizer(config).init(params),
        normalizer_params=running_statistics.init_state(
            specs.Array((obs_size,), jnp.dtype("float32"))
        ),
        buffer=buffer_init(config.buffer_size, obs_size, config.buffer_dtype),
        env_steps=jnp.int32(0),
        grad_steps=jnp.int32(0),
        config=config,
    )


def epsilon_at(config: DDQNConfig, env_steps: jax.Array | int) -> jax.Array:
    """Linear epsilon schedule over ``epsilon_decay_steps`` transitions, then constant."""
    frac = jnp.clip(jnp.asarray(env_steps, jnp.float32) / max(config.epsilon_decay_steps, 1), 0, 1)
    return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)


def act(
    params: tuple[running_statistics.RunningStatisticsState, Params],
    obs: jax.Array,
    rng: jax.Array,
    epsilon: jax.Array | float,
    config: DDQNConfig,
) -> jax.Array:
    """Epsilon-greedy action indices for a batch of observations.

    Args:
        params: ``(normalizer_params, q_params)``, brax's policy-params convention.
        obs: ``[..., obs_size]``.
        rng: PRNG key.
        epsilon: exploration probability (scalar or broadcastable to ``obs.shape[:-1]``).
        config: the DDQN config (network shape, normalisation).

    Returns:
        int32 actions of shape ``obs.shape[:-1]``.
    """
    normalizer_params, q_params = params
    q = make_network(config).apply(normalizer_params, q_params, obs)
    greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
    key_explore, key_action = jax.random.split(rng)
    explore = jax.random.uniform(key_explore, greedy.shape) < epsilon
    random_action = jax.random.randint(key_action, greedy.shape, 0, config.num_actions)
    return jnp.where(explore, random_action, greedy)


def make_policy(config: DDQNConfig) -> Callable[..., types.Policy]:
    """brax-style ``make_policy(params, deterministic=False) -> policy(obs, key)``.

    ``params`` is ``(normalizer_params, q_params)``. Deterministic is greedy; otherwise
    epsilon-greedy with ``epsilon_end``. The policy returns ``(actions, {})`` like brax's.
    """

    def _make(
        params: tuple[running_statistics.RunningStatisticsState, Params],
        deterministic: bool = False,
    ) -> types.Policy:
        epsilon = 0.0 if deterministic else config.epsilon_end

        def policy(obs: jax.Array, key: jax.Array) -> tuple[jax.Array, types.Extra]:
            return act(params, obs, key, epsilon, config), {}

        return policy

    return _make


def _loss(
    params: Params,
    target_params: Params,
    normalizer_params: running_statistics.RunningStatisticsState,
    batch: Transition,
    config: DDQNConfig,
) -> tuple[jax.Array, Metrics]:
    """Weighted Huber loss of the Double-DQN TD error, and diagnostics."""
    net = make_network(config)
    n = batch.obs.shape[0]
    # One online pass over [obs; next_obs]: the next half only selects the argmax action
    # (Double DQN) and must not receive gradients.
    q_both = net.apply(normalizer_params, params, jnp.concatenate([batch.obs, batch.next_obs]))
    q, q_next_online = q_both[:n], jax.lax.stop_gradient(q_both[n:])
    q_sa = jnp.take_along_axis(q, batch.action[:, None].astype(jnp.int32), axis=-1)[:, 0]
    next_action = jnp.argmax(q_next_online, axis=-1)
    q_next_target = net.apply(normalizer_params, target_params, batch.next_obs)
    q_next = jnp.take_along_axis(q_next_target, next_action[:, None], axis=-1)[:, 0]
    target = jax.lax.stop_gradient(batch.reward + config.gamma * batch.discount * q_next)
    td = q_sa - target
    per_item = optax.huber_loss(q_sa, target, delta=config.huber_delta)
    weight_sum = jnp.maximum(jnp.sum(batch.weight), 1.0)
    loss = jnp.sum(batch.weight * per_item) / weight_sum
    metrics = {
        "loss": loss,
        "q_mean": jnp.mean(q_sa),
        "target_mean": jnp.mean(target),
        "td_abs": jnp.sum(batch.weight * jnp.abs(td)) / weight_sum,
    }
    return loss, metrics


def update(state: TrainState, batch: Transition) -> tuple[TrainState, Metrics]:
    """One Adam step on the Double-DQN loss; copies online -> target every period.

    The target network receives the *post-update* online parameters when the new gradient
    step count is a multiple of ``target_update_period`` (steps 250, 500, ...).
    """
    config = state.config
    (_, metrics), grads = jax.value_and_grad(_loss, has_aux=True)(
        state.params, state.target_params, state.normalizer_params, batch, config
    )
    updates, opt_state = _optimizer(config).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    grad_steps = state.grad_steps + 1
    copy = grad_steps % config.target_update_period == 0
    target_params = jax.tree_util.tree_map(
        lambda online, target: jnp.where(copy, online, target), params, state.target_params
    )
    metrics["grad_norm"] = optax.tree.norm(grads)
    state = state.replace(
        params=params, target_params=target_params, opt_state=opt_state, grad_steps=grad_steps
    )
    return state, metrics


def _learn(state: TrainState, rng: jax.Array) -> tuple[TrainState, Metrics]:
    """``updates_per_step`` gradient steps on fresh uniform samples; mean metrics."""

    def one(st: TrainState, key: jax.Array) -> tuple[TrainState, Metrics]:
        return update(st, buffer_sample(st.buffer, key, st.config.batch_size))

    keys = jax.random.split(rng, state.config.updates_per_step)
    state, metrics = jax.lax.scan(one, state, keys)
    return state, jax.tree_util.tree_map(jnp.mean, metrics)


@flax.struct.dataclass
class _Carry:
    """Loop state of :func:`train`: train state, env state, running episode returns, key."""

    state: TrainState
    env_state: Any
    episode_return: jax.Array
    key: jax.Array


def _make_chunk(env: Any, config: DDQNConfig) -> Callable[[_Carry], tuple[_Carry, Metrics]]:
    """A function running ``steps_per_log`` batched env steps (act, store, learn)."""

    def env_step(carry: _Carry, _: None) -> tuple[_Carry, Metrics]:
        state, env_state = carry.state, carry.env_state
        key, key_act, key_learn = jax.random.split(carry.key, 3)
        # The env may have any leading dims ([A] agents, [W, A] worlds x agents): the agent
        # side works on a flat [B, obs] batch and the action goes back in the env's shape.
        batch_shape = env_state.obs.shape[:-1]
        obs = env_state.obs.reshape((-1, env_state.obs.shape[-1]))
        if config.normalize_observations:
            state = state.replace(
                normalizer_params=running_statistics.update(state.normalizer_params, obs)
            )
        epsilon = epsilon_at(config, state.env_steps)
        action = act((state.normalizer_params, state.params), obs, key_act, epsilon, config)
        next_env_state = env.step(env_state, action.reshape(batch_shape))

        def flat(x: jax.Array) -> jax.Array:
            return jnp.asarray(x, jnp.float32).reshape((-1,))

        done = flat(next_env_state.done)
        truncation = flat(next_env_state.info.get("truncation", jnp.zeros(batch_shape))) * done
        termination = done * (1.0 - truncation)
        next_obs = next_env_state.obs.reshape(obs.shape)
        weight = 1.0 - truncation
        if config.final_obs_key is not None and config.final_obs_key in next_env_state.info:
            # The env kept the real successor: a timeout is then an ordinary bootstrapped step.
            final_obs = next_env_state.info[config.final_obs_key].reshape(obs.shape)
            next_obs = jnp.where(done[:, None] > 0, final_obs, next_obs)
            weight = jnp.ones_like(done)
        if config.ignore_key is not None and config.ignore_key in env_state.info:
            weight = weight * (1.0 - flat(env_state.info[config.ignore_key]))
        transitions = Transition(
            obs=obs,
            action=action,
            reward=flat(next_env_state.reward),
            discount=1.0 - termination,
            next_obs=next_obs,
            weight=weight,
        )
        state = state.replace(
            buffer=buffer_add(state.buffer, transitions),
            env_steps=state.env_steps + obs.shape[0],
        )

        # Before min_replay_size is reached the learn branch is skipped; it must still return
        # metrics of the same structure, so build zeros from its abstract output.
        metric_shapes = jax.eval_shape(_learn, state, key_learn)[1]

        def skip(st: TrainState, _: jax.Array) -> tuple[TrainState, Metrics]:
            return st, jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), metric_shapes)

        learning = state.buffer.size >= config.min_replay_size
        state, learn_metrics = jax.lax.cond(learning, _learn, skip, state, key_learn)

        episode_return = carry.episode_return + transitions.reward
        step_metrics = {
            **learn_metrics,
            "learning": learning.astype(jnp.float32),
            "epsilon": epsilon,
            "reward_sum": jnp.sum(transitions.reward),
            "episodes": jnp.sum(done),
            "episode_return_sum": jnp.sum(episode_return * done),
            "timeouts": jnp.sum(truncation),
            # mjnav envs report each agent-episode's outcome (1 = goal): success for the curves.
            "goals": jnp.sum(flat(next_env_state.info["outcome"]) == 1.0)
            if "outcome" in next_env_state.info
            else jnp.zeros(()),
        }
        carry = _Carry(
            state=state,
            env_state=next_env_state,
            episode_return=episode_return * (1.0 - done),
            key=key,
        )
        return carry, step_metrics

    def chunk(carry: _Carry) -> tuple[_Carry, Metrics]:
        carry, m = jax.lax.scan(env_step, carry, None, length=config.steps_per_log)
        n_learn = jnp.maximum(jnp.sum(m["learning"]), 1.0)
        learn_keys = ("loss", "q_mean", "target_mean", "td_abs", "grad_norm")
        batch = carry.episode_return.shape[0]
        out = {k: jnp.sum(m[k] * m["learning"]) / n_learn for k in learn_keys}
        out.update(
            epsilon=m["epsilon"][-1],
            reward_per_step=jnp.sum(m["reward_sum"]) / (config.steps_per_log * batch),
            episodes=jnp.sum(m["episodes"]),
            episode_return=jnp.sum(m["episode_return_sum"])
            / jnp.maximum(jnp.sum(m["episodes"]), 1.0),
            timeouts=jnp.sum(m["timeouts"]),
            goal_rate=jnp.sum(m["goals"]) / jnp.maximum(jnp.sum(m["episodes"]), 1.0),
            buffer_size=carry.state.buffer.size.astype(jnp.float32),
            grad_steps=carry.state.grad_steps.astype(jnp.float32),
        )
        return carry, out

    return chunk


def train(
    env: Any,
    config: DDQNConfig,
    rng: jax.Array,
    progress_fn: ProgressFn | None = None,
) -> tuple[TrainState, dict[str, float]]:
    """Trains Double DQN on a batched brax-style env (see the module docstring for its API).

    Args:
        env: batched env; ``reset(key)`` -> state with ``obs [*batch, obs_size]``,
            ``step(state, action [*batch] int32)`` -> state with ``reward/done [*batch]`` and
            ``info['truncation'] [*batch]``; finished elements are reset by the env.
        config: hyperparameters; ``num_beams``/``frames`` must match the env's observation.
        rng: PRNG key.
        progress_fn: called as ``progress_fn(env_steps, metrics)`` after every chunk of
            ``steps_per_log`` batched steps, with Python floats: ``loss``, ``q_mean``,
            ``target_mean``, ``td_abs``, ``grad_norm`` (means over the chunk's gradient steps;
            0 before learning starts), ``epsilon``, ``reward_per_step``, ``episodes``,
            ``episode_return`` (mean undiscounted return of episodes finished in the chunk),
            ``timeouts``, ``goal_rate`` (share of finished agent-episodes that reached the goal,
            where the env reports ``info['outcome']``), ``buffer_size``, ``grad_steps``.

    Returns:
        ``(state, metrics)``: the final train state (online params in ``state.params``;
        ``make_policy(config)((state.normalizer_params, state.params))`` acts) and the last
        chunk's metrics.
    """
    key_reset, key_init, key_loop = jax.random.split(rng, 3)
    env_state = jax.jit(env.reset)(key_reset)
    obs_size = env_state.obs.shape[-1]
    batch = math.prod(env_state.obs.shape[:-1])
    if batch > config.buffer_size:
        raise ConfigError(
            "ddqn.buffer_size", f"{config.buffer_size} is below the env batch {batch}"
        )
    carry = _Carry(
        state=init(key_init, int(obs_size), config),
        env_state=env_state,
        episode_return=jnp.zeros((batch,), jnp.float32),
        key=key_loop,
    )
    # Donating the carry lets XLA update the (large) replay buffer in place on accelerators;
    # the CPU backend does not implement donation and would only warn.
    donate = () if jax.default_backend() == "cpu" else (0,)
    chunk = jax.jit(_make_chunk(env, config), donate_argnums=donate)
    num_chunks = max(1, math.ceil(config.num_timesteps / (batch * config.steps_per_log)))
    metrics: dict[str, float] = {}
    for _ in range(num_chunks):
        carry, chunk_metrics = chunk(carry)
        metrics = {k: float(v) for k, v in jax.device_get(chunk_metrics).items()}
        if progress_fn is not None:
            progress_fn(int(carry.state.env_steps), metrics)
    return carry.state, metrics


__all__ = [
    "DDQNConfig",
    "ReplayBuffer",
    "TrainState",
    "Transition",
    "act",
    "buffer_add",
    "buffer_init",
    "buffer_sample",
    "epsilon_at",
    "init",
    "make_network",
    "make_policy",
    "train",
    "update",
]
