"""Policy, value and Q networks of the paper (section 2.2), in flax, pluggable into brax PPO.

The observation of one agent is a flat float vector of size ``frames * (num_beams + 5)``::

    [lidar: frames*num_beams (frame-major, oldest frame first),
     goal_dir: frames*2, goal_dist: frames*1, vel: frames*2]

The torso (:class:`LidarTorso`) is the paper's 7-hidden-layer network:

* lidar, reshaped to ``[frames (channels), beams]`` -> Conv1D(16, kernel 7, stride 3) ->
  Conv1D(32, kernel 5, stride 2) -> flatten -> Dense 256,
* goal_dir (all frames) -> Dense 32, goal_dist -> Dense 16, vel -> Dense 32,
* concat -> Dense 384; ReLU after every one of the seven layers.

**Lidar front end** (``lidar_pool = k``, default 1 = the paper): all beams are still cast and
observed, but the torso first takes the minimum over windows of ``k`` adjacent beams of every frame
(the nearest return of each window, so a thin obstacle seen by one beam stays visible), then runs the
same convolutions on ``ceil(num_beams / k)`` positions. The last window is padded with its own last
beam, which leaves its minimum unchanged. The minimum is taken on the normalised scan (brax normalises
the flat observation before the network; neighbouring beams have nearly the same statistics). At
1081 beams and ``k = 8`` the lidar feature shrinks from 5696 to 640 entries and the policy network
from 1.59 M to 0.30 M parameters: the cheaper input for CPU training.

Both convolutions use VALID padding (no zero-padding of the scan ends): the paper does not say,
the beams at the two ends of a 270 degree scan are not neighbours of anything beyond them, and
VALID gives the smaller of the two candidate sizes. At 1081 beams the conv lengths are
``(1081 - 7) // 3 + 1 = 359`` and ``(359 - 5) // 2 + 1 = 178``, so the flattened lidar feature has
``178 * 32 = 5696`` entries and the Dense 256 on it holds most of the ~1.59 M torso parameters.

Heads:

* continuous PPO: a Gaussian over the *pre-tanh* action with a learned standard deviation
  (state-independent by default, as in OpenAI baselines which the paper follows; optionally a
  head output), squashed by tanh exactly like brax's ``NormalTanhDistribution``. **The policy's
  actions lie in [-1, 1] per dimension; the environment maps [-1, 1] affinely to the action
  limits** (v in [0, 0.6], omega in [-1.5, 1.5]). Keeping the network in [-1, 1] means the
  checkpoint does not depend on the robot's limits and brax's distribution is used unchanged.
* discrete PPO: ``num_discrete`` logits and :class:`CategoricalDistribution`; the action is an
  int32 index of shape ``[...]`` (no trailing action axis), which the env maps to (v, omega).
* value: a separate network with the same torso architecture and its own parameters -> Dense 1.
* DDQN: :func:`make_q_network`, the torso -> Dense(num_actions).

Observation normalisation is brax's: the ``preprocess_observations_fn`` that
``brax.training.agents.ppo.train.train`` passes (``running_statistics.normalize`` when
``normalize_observations=True``) is applied to the flat vector before the torso splits it.

A checkpoint stores the JSON-able dict of :func:`default_network_spec`; on load
:func:`network_factory_from_spec` rebuilds the identical factory (a ``functools.partial`` of
:func:`make_ppo_networks`) to pass as ``network_factory`` to brax PPO.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from brax.training import distribution, networks, types
from brax.training.agents.ppo import networks as ppo_networks
from flax import linen as nn

from mjnav.errors import ConfigError
from mjnav.sim.observation import ObsLayout

ActionSpace = Literal["continuous", "discrete"]
StdType = Literal["param", "head"]
KernelInit = Literal["orthogonal", "lecun_uniform"]
ComputeDtype = Literal["float32", "bfloat16"]
COMPUTE_DTYPES: dict[str, Any] = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}


SPEC_NAME = "mjnav.lidar_ppo"
SPEC_VERSION = 1


def observation_size_for(num_beams: int, frames: int) -> int:
    """Length of one agent's flat observation vector for ``num_beams`` beams and ``frames``."""
    return ObsLayout(num_beams, frames).size


def pooled_beams(num_beams: int, lidar_pool: int) -> int:
    """Beam positions the convolutions see after the min-over-windows front end."""
    return -(-num_beams // lidar_pool)


# The two VALID convolutions (kernel 7 stride 3, kernel 5 stride 2) need this many positions.
MIN_CONV_BEAMS = 19


def check_lidar_pool(num_beams: int, lidar_pool: Any) -> None:
    """Raises ConfigError unless ``lidar_pool`` is a window size the torso can use."""
    if isinstance(lidar_pool, bool) or not isinstance(lidar_pool, int) or lidar_pool < 1:
        raise ConfigError("lidar_pool", f"must be a positive integer, got {lidar_pool!r}")
    # 1 is the paper's network, whatever the beam count (tests run it on a few beams).
    if lidar_pool > 1 and pooled_beams(num_beams, lidar_pool) < MIN_CONV_BEAMS:
        raise ConfigError(
            "lidar_pool",
            f"{lidar_pool} leaves {pooled_beams(num_beams, lidar_pool)} positions of {num_beams} "
            f"beams; the convolutions need at least {MIN_CONV_BEAMS} "
            f"(lidar_pool <= {max(1, num_beams // MIN_CONV_BEAMS)})",
        )


def pool_lidar_min(scan: jax.Array, lidar_pool: int) -> jax.Array:
    """Minimum over windows of ``lidar_pool`` adjacent beams on the last axis (``[..., B]`` ->
    ``[..., ceil(B / k)]``); the last window is padded with its last beam."""
    if lidar_pool == 1:
        return scan
    n = scan.shape[-1]
    windows = pooled_beams(n, lidar_pool)
    pad = windows * lidar_pool - n
    if pad:
        scan = jnp.pad(scan, [(0, 0)] * (scan.ndim - 1) + [(0, pad)], mode="edge")
    return scan.reshape(scan.shape[:-1] + (windows, lidar_pool)).min(axis=-1)


def _kernel_init(kind: KernelInit, scale: float) -> nn.initializers.Initializer:
    """Kernel initialiser; ``scale`` is the orthogonal gain (ignored for lecun_uniform)."""
    if kind == "orthogonal":
        # OpenAI baselines (which the paper's PPO/A2C follow) use orthogonal init with gain
        # sqrt(2) for ReLU layers, 0.01 for the policy output and 1.0 for the value output.
        return nn.initializers.orthogonal(scale)
    if kind == "lecun_uniform":
        return nn.initializers.lecun_uniform()
    raise ConfigError("network.kernel_init", f"unknown initialiser {kind!r}")


class LidarTorso(nn.Module):
    """The paper's 7-hidden-layer torso; maps ``[..., frames*(num_beams+5)]`` to ``[..., 384]``.

    Attributes:
        num_beams: lidar beams per frame.
        frames: number of stacked frames (the paper uses 4).
        kernel_init: ``"orthogonal"`` (gain sqrt 2, baselines) or ``"lecun_uniform"`` (brax).
        compute_dtype: dtype of the layers' arithmetic; parameters stay float32 either way and the
            feature is returned as float32 (``"bfloat16"`` halves the SGD cost on a GPU).
    """

    num_beams: int
    frames: int
    kernel_init: KernelInit = "orthogonal"
    compute_dtype: ComputeDtype = "float32"
    lidar_pool: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """Returns the 384-unit feature of every observation; leading dims are kept."""
        check_lidar_pool(self.num_beams, self.lidar_pool)
        n, f = self.num_beams, self.frames
        expected = observation_size_for(n, f)
        if obs.shape[-1] != expected:
            raise ConfigError(
                "network",
                f"observation has {obs.shape[-1]} entries but num_beams={n}, frames={f} "
                f"need {expected}",
            )
        init = _kernel_init(self.kernel_init, math.sqrt(2.0))
        if self.compute_dtype not in COMPUTE_DTYPES:
            raise ConfigError(
                "network.compute_dtype",
                f"unknown dtype {self.compute_dtype!r} (one of {', '.join(COMPUTE_DTYPES)})",
            )
        dt = COMPUTE_DTYPES[self.compute_dtype]
        conv = functools.partial(nn.Conv, padding="VALID", kernel_init=init, dtype=dt)
        dense = functools.partial(nn.Dense, kernel_init=init, dtype=dt)
        batch_shape = obs.shape[:-1]
        parts = ObsLayout(n, f).split(obs)
        lidar, goal_dir, goal_dist, vel = (
            parts[k] for k in ("lidar", "goal_dir", "goal_dist", "vel")
        )

        # Frames are the conv channels. flax convolutions are channel-last, so [F, N] becomes
        # [N, F]; flattening the batch dims first keeps the conv independent of how many
        # leading axes (time, env, agent) the caller has.
        x = pool_lidar_min(lidar.reshape((-1, f, n)), self.lidar_pool).transpose((0, 2, 1))
        x = nn.relu(conv(16, (7,), (3,), name="lidar_conv1")(x))
        x = nn.relu(conv(32, (5,), (2,), name="lidar_conv2")(x))
        x = x.reshape(batch_shape + (x.shape[-2] * x.shape[-1],))
        lidar_feat = nn.relu(dense(256, name="lidar_dense")(x))

        goal_dir_feat = nn.relu(dense(32, name="goal_dir_dense")(goal_dir))
        goal_dist_feat = nn.relu(dense(16, name="goal_dist_dense")(goal_dist))
        vel_feat = nn.relu(dense(32, name="vel_dense")(vel))

        merged = jnp.concatenate([lidar_feat, goal_dir_feat, goal_dist_feat, vel_feat], axis=-1)
        # The heads (and so log-probs, values and losses) stay float32.
        return nn.relu(dense(384, name="merge_dense")(merged)).astype(jnp.float32)


def _torso(head: Any) -> LidarTorso:
    """The torso of a policy/value/Q module, from the module's own torso fields (named ``torso`` in
    the params, which checkpoints and the exports read)."""
    return LidarTorso(
        head.num_beams,
        head.frames,
        head.kernel_init,
        getattr(head, "compute_dtype", "float32"),
        head.lidar_pool,
        name="torso",
    )


def _inverse_softplus(y: float) -> float:
    """x with softplus(x) == y (y > 0), to initialise a softplus-parameterised std."""
    return math.log(math.expm1(y))


class PolicyModule(nn.Module):
    """Torso + policy head producing the distribution parameters brax's PPO expects.

    Attributes:
        num_beams: lidar beams per frame.
        frames: stacked frames.
        param_size: output size (``2*action_size`` continuous, ``num_discrete`` discrete).
        action_space: ``"continuous"`` or ``"discrete"``.
        std_type: continuous only; ``"param"`` = one learned std per action dimension
            (state-independent, as baselines), ``"head"`` = std is a head output.
        init_noise_std: continuous only; std of the pre-tanh Gaussian at initialisation.
        min_std: continuous only; the ``min_std`` the distribution adds after softplus.
        kernel_init: initialiser family, see :class:`LidarTorso`.
        compute_dtype: the torso's arithmetic dtype, see :class:`LidarTorso`.
        lidar_pool: the torso's min-over-windows front end, see :class:`LidarTorso`.
    """

    num_beams: int
    frames: int
    param_size: int
    action_space: ActionSpace = "continuous"
    std_type: StdType = "param"
    init_noise_std: float = 1.0
    min_std: float = 1e-3
    kernel_init: KernelInit = "orthogonal"
    compute_dtype: ComputeDtype = "float32"
    lidar_pool: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """Returns ``[..., param_size]`` distribution parameters."""
        h = _torso(self)(obs)
        # A small output gain starts the policy near uniform / zero mean (baselines: 0.01).
        head_init = _kernel_init(self.kernel_init, 0.01)
        if self.action_space == "discrete":
            return nn.Dense(self.param_size, kernel_init=head_init, name="logits")(h)
        action_size = self.param_size // 2
        # NormalTanhDistribution computes std = softplus(raw) + min_std; this offset makes the
        # initial std equal init_noise_std.
        raw_std0 = _inverse_softplus(self.init_noise_std - self.min_std)
        if self.std_type == "param":
            mean = nn.Dense(action_size, kernel_init=head_init, name="mean")(h)
            raw_std = self.param(
                "raw_std", nn.initializers.constant(raw_std0), (action_size,), jnp.float32
            )
            raw_std = jnp.broadcast_to(raw_std, mean.shape)
        else:
            out = nn.Dense(2 * action_size, kernel_init=head_init, name="mean_std")(h)
            mean, raw_std = out[..., :action_size], out[..., action_size:] + raw_std0
        return jnp.concatenate([mean, raw_std], axis=-1)


class ValueModule(nn.Module):
    """Torso (own parameters) + Dense 1; returns ``[..., 1]``.

    Attributes:
        num_beams: lidar beams per frame.
        frames: stacked frames.
        kernel_init: initialiser family, see :class:`LidarTorso`.
        compute_dtype: the torso's arithmetic dtype, see :class:`LidarTorso`.
        lidar_pool: the torso's min-over-windows front end, see :class:`LidarTorso`.
    """

    num_beams: int
    frames: int
    kernel_init: KernelInit = "orthogonal"
    compute_dtype: ComputeDtype = "float32"
    lidar_pool: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """Returns the state value with a trailing axis of 1."""
        h = _torso(self)(obs)
        return nn.Dense(1, kernel_init=_kernel_init(self.kernel_init, 1.0), name="value")(h)


class QModule(nn.Module):
    """Torso + Dense(num_actions): one Q value per discrete action, ``[..., num_actions]``.

    Attributes:
        num_beams: lidar beams per frame.
        frames: stacked frames.
        num_actions: number of discrete actions.
        kernel_init: initialiser family, see :class:`LidarTorso`.
        lidar_pool: the torso's min-over-windows front end, see :class:`LidarTorso`.
    """

    num_beams: int
    frames: int
    num_actions: int = 10
    kernel_init: KernelInit = "orthogonal"
    lidar_pool: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """Returns Q(obs, a) for every action a."""
        h = _torso(self)(obs)
        return nn.Dense(
            self.num_actions, kernel_init=_kernel_init(self.kernel_init, 1.0), name="q"
        )(h)


class _Categorical:
    """Categorical distribution over the last axis of ``logits`` (one sample = one int index).

    ``loc`` and ``scale`` exist only because brax's ``compute_ppo_loss`` logs
    ``mean/min/max`` of ``dist.loc`` and ``dist.scale`` unconditionally; here they are the
    logits and the probabilities, so the "policy_dist_*_std" metrics are probabilities.
    """

    def __init__(self, logits: jax.Array) -> None:
        self.logits = logits
        self.log_probs = jax.nn.log_softmax(logits, axis=-1)
        self.loc = logits
        self.scale = jnp.exp(self.log_probs)

    def sample(self, seed: jax.Array) -> jax.Array:
        """Draws one action index per leading element."""
        return jax.random.categorical(seed, self.logits, axis=-1).astype(jnp.int32)

    def mode(self) -> jax.Array:
        """The most probable action index."""
        return jnp.argmax(self.logits, axis=-1).astype(jnp.int32)

    def log_prob(self, x: jax.Array) -> jax.Array:
        """log p(x) for integer indices ``x`` of shape ``logits.shape[:-1]``."""
        idx = x.astype(jnp.int32)[..., None]
        return jnp.take_along_axis(self.log_probs, idx, axis=-1)[..., 0]

    def entropy(self) -> jax.Array:
        """Exact entropy, shape ``logits.shape[:-1]``."""
        return -jnp.sum(self.scale * self.log_probs, axis=-1)

    def kl_divergence(self, old_dist: _Categorical) -> jax.Array:
        """KL(old_dist || self), the direction brax's normal distribution uses."""
        return jnp.sum(old_dist.scale * (old_dist.log_probs - self.log_probs), axis=-1)


class CategoricalDistribution(distribution.ParametricDistribution):
    """brax ``ParametricDistribution`` over ``num_actions`` discrete actions.

    Actions are int32 indices with shape ``parameters.shape[:-1]`` (``event_ndims=0``); there
    is no postprocessing, so ``sample == sample_no_postprocessing`` and brax's PPO stores the
    same index as ``raw_action`` and passes it to ``env.step``.
    """

    def __init__(self, num_actions: int) -> None:
        """Args: num_actions: number of logits (= discrete actions)."""
        super().__init__(
            param_size=num_actions,
            postprocessor=distribution.IdentityPostprocessor(),
            event_ndims=0,
            reparametrizable=False,
        )

    def create_dist(self, parameters: jax.Array) -> _Categorical:
        """Distribution object for logits ``parameters``."""
        return _Categorical(parameters)

    def log_prob(self, parameters: jax.Array, actions: jax.Array) -> jax.Array:
        """log pi(actions); no Jacobian term since there is no postprocessor."""
        return self.create_dist(parameters).log_prob(actions)

    def entropy(self, parameters: jax.Array, seed: jax.Array) -> jax.Array:
        """Exact entropy; ``seed`` is unused (kept for brax's signature)."""
        del seed
        return self.create_dist(parameters).entropy()


def _state_obs_size(observation_size: types.ObservationSize, obs_key: str) -> int:
    """Flat length of the observation, accepting what brax passes (int, shape tuple, dict)."""
    if isinstance(observation_size, Mapping):
        observation_size = observation_size[obs_key]
    # brax PPO passes the per-env shape tuple, e.g. (4344,); the last entry is the length.
    return int(jax.tree_util.tree_leaves(observation_size)[-1])


def _preprocessed(
    preprocess_observations_fn: types.PreprocessObservationFn,
    processor_params: Any,
    obs: types.Observation,
    obs_key: str,
) -> jax.Array:
    """Selects the flat vector from a dict observation (as brax does) and normalises it."""
    if isinstance(obs, Mapping):
        return preprocess_observations_fn(
            obs[obs_key], networks.normalizer_select(processor_params, obs_key)
        )
    return preprocess_observations_fn(obs, processor_params)


def _feed_forward(
    module: nn.Module,
    obs_size: int,
    preprocess_observations_fn: types.PreprocessObservationFn,
    obs_key: str,
    squeeze_last: bool = False,
) -> networks.FeedForwardNetwork:
    """Wraps ``module`` as brax's ``FeedForwardNetwork`` with ``apply(processor, params, obs)``."""
    dummy_obs = jnp.zeros((1, obs_size), jnp.float32)

    def init(key: jax.Array) -> Any:
        return module.init(key, dummy_obs)

    def apply(processor_params: Any, params: Any, obs: types.Observation) -> jax.Array:
        out = module.apply(
            params, _preprocessed(preprocess_observations_fn, processor_params, obs, obs_key)
        )
        return jnp.squeeze(out, axis=-1) if squeeze_last else out

    return networks.FeedForwardNetwork(init=init, apply=apply)


def make_ppo_networks(
    observation_size: types.ObservationSize,
    action_size: int,
    preprocess_observations_fn: types.PreprocessObservationFn = (
        types.identity_observation_preprocessor
    ),
    *,
    num_beams: int = 1081,
    frames: int = 4,
    action_space: ActionSpace = "continuous",
    num_discrete: int = 10,
    std_type: StdType = "param",
    init_noise_std: float = 1.0,
    min_std: float = 1e-3,
    kernel_init: KernelInit = "orthogonal",
    compute_dtype: ComputeDtype = "float32",
    lidar_pool: int = 1,
    obs_key: str = "state",
) -> ppo_networks.PPONetworks:
    """Builds the paper's policy and value networks for ``brax...ppo.train.train``.

    The signature's first three arguments are brax's ``NetworkFactory`` protocol; everything
    else is keyword-only so ``functools.partial(make_ppo_networks, **spec_kwargs)`` is a
    factory (see :func:`network_factory_from_spec`).

    Args:
        observation_size: flat observation length (int, brax's shape tuple, or a dict holding
            ``obs_key``); must equal ``frames * (num_beams + 5)``.
        action_size: continuous: action dimensions (2 for (v, omega)). Discrete: ignored, the
            number of actions is ``num_discrete`` and actions are int32 indices of shape [...].
        preprocess_observations_fn: brax's observation preprocessor (normalisation).
        num_beams: lidar beams per frame.
        frames: stacked frames.
        action_space: ``"continuous"`` (tanh-squashed Gaussian, actions in [-1, 1]; the env
            maps them to the limits) or ``"discrete"`` (categorical).
        num_discrete: number of discrete actions.
        std_type: ``"param"`` (state-independent learned std) or ``"head"`` (std from the head).
        init_noise_std: initial std of the pre-tanh Gaussian.
        min_std: lower bound added to the softplus std (brax ``NormalTanhDistribution``).
        kernel_init: ``"orthogonal"`` (baselines gains) or ``"lecun_uniform"``.
        compute_dtype: ``"float32"`` or ``"bfloat16"`` arithmetic in the torsos (params float32).
        lidar_pool: the lidar front end: minimum over windows of this many adjacent beams before
            the convolutions (1 = the paper's full scan; see the module docstring).
        obs_key: key of the flat vector when observations are dicts.

    Returns:
        brax ``PPONetworks`` whose ``policy_network``/``value_network`` have
        ``init(key)`` and ``apply(normalizer_params, params, obs)``.
    """
    obs_size = _state_obs_size(observation_size, obs_key)
    expected = observation_size_for(num_beams, frames)
    if obs_size != expected:
        raise ConfigError(
            "network",
            f"observation size {obs_size} does not match num_beams={num_beams}, "
            f"frames={frames} (expected {expected})",
        )
    check_lidar_pool(num_beams, lidar_pool)
    if action_space == "continuous":
        if init_noise_std <= min_std:
            raise ConfigError("network.init_noise_std", f"must exceed min_std={min_std}")
        if std_type not in ("param", "head"):
            raise ConfigError("network.std_type", f"must be 'param' or 'head', got {std_type!r}")
        dist: distribution.ParametricDistribution = distribution.NormalTanhDistribution(
            event_size=action_size, min_std=min_std
        )
    elif action_space == "discrete":
        if num_discrete < 2:
            raise ConfigError("network.num_discrete", f"must be >= 2, got {num_discrete}")
        dist = CategoricalDistribution(num_discrete)
    else:
        raise ConfigError(
            "network.action_space", f"must be 'continuous' or 'discrete', got {action_space!r}"
        )

    policy_module = PolicyModule(
        num_beams=num_beams,
        frames=frames,
        param_size=dist.param_size,
        action_space=action_space,
        std_type=std_type,
        init_noise_std=init_noise_std,
        min_std=min_std,
        kernel_init=kernel_init,
        compute_dtype=compute_dtype,
        lidar_pool=lidar_pool,
    )
    value_module = ValueModule(
        num_beams=num_beams,
        frames=frames,
        kernel_init=kernel_init,
        compute_dtype=compute_dtype,
        lidar_pool=lidar_pool,
    )
    return ppo_networks.PPONetworks(
        policy_network=_feed_forward(policy_module, obs_size, preprocess_observations_fn, obs_key),
        value_network=_feed_forward(
            value_module, obs_size, preprocess_observations_fn, obs_key, squeeze_last=True
        ),
        parametric_action_distribution=dist,
    )


def make_q_network(
    num_beams: int,
    frames: int,
    num_actions: int = 10,
    preprocess_observations_fn: types.PreprocessObservationFn = (
        types.identity_observation_preprocessor
    ),
    kernel_init: KernelInit = "orthogonal",
) -> networks.FeedForwardNetwork:
    """The DDQN Q-network: the paper's torso + Dense(num_actions).

    Args:
        num_beams: lidar beams per frame.
        frames: stacked frames.
        num_actions: number of discrete actions.
        preprocess_observations_fn: observation preprocessor, as for the PPO networks.
        kernel_init: initialiser family, see :class:`LidarTorso`.

    Returns:
        ``FeedForwardNetwork`` with ``init(key)`` and
        ``apply(normalizer_params, params, obs) -> [..., num_actions]``.
    """
    module = QModule(
        num_beams=num_beams, frames=frames, num_actions=num_actions, kernel_init=kernel_init
    )
    return _feed_forward(
        module, observation_size_for(num_beams, frames), preprocess_observations_fn, "state"
    )


def count_parameters(params: Any) -> int:
    """Number of scalars in a parameter pytree (works on ``jax.eval_shape`` output too)."""
    return int(
        sum(np.prod(leaf.shape, dtype=np.int64) for leaf in jax.tree_util.tree_leaves(params))
    )


def ppo_parameter_counts(spec: Mapping[str, Any], action_size: int = 2) -> dict[str, int]:
    """Parameter counts ``{"policy", "value", "total"}`` of the networks a spec builds.

    Uses ``jax.eval_shape`` so nothing is allocated or computed.
    """
    factory = network_factory_from_spec(spec)
    nets = factory(observation_size_for(spec["num_beams"], spec["frames"]), action_size)
    key = jax.random.PRNGKey(0)
    policy = count_parameters(jax.eval_shape(nets.policy_network.init, key))
    value = count_parameters(jax.eval_shape(nets.value_network.init, key))
    return {"policy": policy, "value": value, "total": policy + value}


# Keys of a network spec and the JSON types they must have; the defaults come from
# make_ppo_networks so the two cannot drift apart.
_SPEC_KWARGS: dict[str, type | tuple[type, ...]] = {
    "num_beams": int,
    "frames": int,
    "action_space": str,
    "num_discrete": int,
    "std_type": str,
    "init_noise_std": (int, float),
    "min_std": (int, float),
    "kernel_init": str,
    "compute_dtype": str,
    "lidar_pool": int,
    "obs_key": str,
}


def default_network_spec(
    num_beams: int = 1081,
    frames: int = 4,
    action_space: ActionSpace = "continuous",
    compute_dtype: ComputeDtype = "float32",
    lidar_pool: int = 1,
) -> dict[str, Any]:
    """The JSON-able description of the paper's networks, to store in a checkpoint.

    Every keyword of :func:`make_ppo_networks` is spelled out (not left to defaults), so a
    checkpoint rebuilds the same networks even if a default changes later.
    """
    defaults = make_ppo_networks.__kwdefaults__
    spec: dict[str, Any] = {"name": SPEC_NAME, "version": SPEC_VERSION}
    spec.update({k: defaults[k] for k in _SPEC_KWARGS})
    spec.update(
        num_beams=num_beams,
        frames=frames,
        action_space=action_space,
        compute_dtype=compute_dtype,
        lidar_pool=lidar_pool,
    )
    return spec


def network_factory_from_spec(
    spec: Mapping[str, Any],
) -> Callable[..., ppo_networks.PPONetworks]:
    """Rebuilds the brax ``network_factory`` a spec describes.

    Args:
        spec: a dict as returned by :func:`default_network_spec` (possibly after a JSON round
            trip); keys other than ``name``/``version`` are keyword arguments of
            :func:`make_ppo_networks`, missing ones take its defaults.

    Returns:
        ``functools.partial(make_ppo_networks, **kwargs)``, callable as
        ``factory(observation_size, action_size, preprocess_observations_fn=...)``.

    Raises:
        ConfigError: unknown name/version, unknown key or a value of the wrong type.
    """
    if spec.get("name", SPEC_NAME) != SPEC_NAME:
        raise ConfigError("network.name", f"expected {SPEC_NAME!r}, got {spec.get('name')!r}")
    if spec.get("version", SPEC_VERSION) != SPEC_VERSION:
        raise ConfigError(
            "network.version", f"unsupported version {spec.get('version')!r} (have {SPEC_VERSION})"
        )
    kwargs: dict[str, Any] = {}
    for key, value in spec.items():
        if key in ("name", "version"):
            continue
        if key not in _SPEC_KWARGS:
            raise ConfigError(f"network.{key}", f"unknown key (known: {sorted(_SPEC_KWARGS)})")
        expected_type = _SPEC_KWARGS[key]
        # bool is an int subclass in Python; a JSON true is never a valid beam count.
        if isinstance(value, bool) or not isinstance(value, expected_type):
            raise ConfigError(f"network.{key}", f"wrong type {type(value).__name__}: {value!r}")
        kwargs[key] = float(value) if expected_type == (int, float) else value
    return functools.partial(make_ppo_networks, **kwargs)
