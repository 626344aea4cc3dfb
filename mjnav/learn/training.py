"""Training: multi-agent, multi-world batches for Brax PPO (and A2C through it), and DDQN.

Brax's PPO wants one reward, value, done and truncation per batch element, and its whole-env auto-reset
is wrong for per-agent episodes. :class:`AgentBatchEnv` therefore makes every *agent* of every world
instance one batch element: it holds several worlds, each with its own agent count and number of
parallel instances, steps them all, and concatenates their agents into one flat batch, so each update
merges the data of all worlds (the paper trains all known worlds in parallel). Agents restart inside
``NavEnv``; nothing is reset from outside. It is passed to ``brax.training.agents.ppo.train`` with
``wrap_env=False``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from mjnav.errors import ConfigError, MjnavError
from mjnav.sim.env import REWARD_TERMS, NavEnv, make_env


def _brax_compat() -> None:
    """brax 0.14.2 calls ``jax.device_put_replicated``, which newer JAX releases removed."""
    if not hasattr(jax, "device_put_replicated"):

        def device_put_replicated(x: Any, devices: Sequence[Any]) -> Any:
            return jax.tree.map(
                lambda a: (
                    jax.device_put_sharded([a] * len(devices), devices)
                    if hasattr(jax, "device_put_sharded")
                    else jnp.stack([a] * len(devices))
                ),
                x,
            )

        jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]


@dataclasses.dataclass(frozen=True)
class WorldSlot:
    """One world of a training batch: its environment and how many parallel instances run."""

    env: NavEnv
    num_worlds: int

    @property
    def num_agents(self) -> int:
        return self.env.num_agents * self.num_worlds

    @property
    def label(self) -> str:
        """``<world>_<agents>``, the key of this world's metrics (e.g. ``intersection_16``)."""
        return f"{self.env.world.name}_{self.env.num_agents}"


class AgentBatchEnv(Env):
    """Several ``NavEnv`` worlds flattened into one batch of agents (``[N, ...]``, N = sum W_k A_k).

    ``reset(keys)`` takes ``[N, 2]`` keys (Brax passes one per batch element; the first ``sum W_k``
    are used, one per world instance) and ``step(state, action [N, ...])`` steps every instance.
    ``state.info`` holds what Brax's training loop reads: ``truncation``, ``time_out`` (timeouts
    bootstrap), ``episode_done`` and ``episode_metrics``; per-agent outcome codes are in ``outcome``.
    """

    def __init__(self, slots: Sequence[WorldSlot]) -> None:
        if not slots:
            raise ConfigError("worlds", "at least one world is needed")
        sizes = {s.env.observation_size for s in slots}
        if len(sizes) != 1:
            raise ConfigError("worlds", f"worlds disagree on the observation size: {sorted(sizes)}")
        spaces = {s.env.config.action_space for s in slots}
        if len(spaces) != 1:
            raise ConfigError("worlds", f"worlds disagree on the action space: {sorted(spaces)}")
        self.slots = tuple(slots)
        self.num_envs = sum(s.num_agents for s in slots)
        self._obs_size = sizes.pop()
        self._action_space = spaces.pop()
        self._action_size = slots[0].env.action_size

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "mjx"

    def _flatten(self, states: Sequence[State]) -> State:
        cat = lambda xs: jnp.concatenate([x.reshape((-1,) + x.shape[2:]) for x in xs])  # noqa: E731
        done = cat([s.done for s in states])
        trunc = cat([s.info["truncation"] for s in states])
        outcome = cat([s.info["outcome"] for s in states])
        terms = {k: cat([s.info["terms"][k] for s in states]) for k in REWARD_TERMS}
        info = {
            "inner": tuple(states),
            "truncation": trunc,
            "time_out": trunc,
            "episode_done": done,
            "episode_metrics": {"reward": cat([s.reward for s in states])},
            "outcome": outcome,
            "terms": terms,
        }
        return State(
            pipeline_state=None,
            obs=cat([s.obs for s in states]),
            reward=cat([s.reward for s in states]),
            done=done,
            metrics={},
            info=info,
        )

    def reset(self, rng: jax.Array) -> State:
        keys = (
            rng.reshape(-1, rng.shape[-1]) if rng.ndim > 1 else jax.random.split(rng, self.num_envs)
        )
        states, start = [], 0
        for slot in self.slots:
            k = keys[start : start + slot.num_worlds]
            if k.shape[0] < slot.num_worlds:  # fewer keys than instances: derive the rest
                k = jax.random.split(keys[0], slot.num_worlds)
            states.append(jax.vmap(slot.env.reset)(k))
            start += slot.num_worlds
        return self._flatten(states)

    def step(self, state: State, action: jax.Array) -> State:
        states, start = [], 0
        for slot, inner in zip(self.slots, state.info["inner"], strict=True):
            n = slot.num_agents
            a = action[start : start + n].reshape(
                (slot.num_worlds, slot.env.num_agents) + action.shape[1:]
            )
            states.append(jax.vmap(slot.env.step)(inner, a))
            start += n
        return self._flatten(states)


def parse_world_spec(spec: str, default_worlds: int) -> tuple[str, int | None, int]:
    """``NAME[:AGENTS[:INSTANCES]]`` -> (name, agents or None for the world's default, instances)."""
    parts = spec.split(":")
    if not parts[0] or len(parts) > 3:
        raise ConfigError("worlds", f"expected NAME[:AGENTS[:INSTANCES]], got {spec!r}")
    try:
        agents = int(parts[1]) if len(parts) > 1 and parts[1] else None
        worlds = int(parts[2]) if len(parts) > 2 else default_worlds
    except ValueError:
        raise ConfigError(
            "worlds", f"agent and instance counts must be integers in {spec!r}"
        ) from None
    if (agents is not None and agents < 1) or worlds < 1:
        raise ConfigError("worlds", f"counts must be positive in {spec!r}")
    return parts[0], agents, worlds


@dataclasses.dataclass
class TrainConfig:
    """A training run; both the CLI's options and the config saved next to the checkpoints.

    Attributes:
      preset: name of the preset the values came from.
      algo: ``ppo``, ``a2c`` (PPO machinery: one pass over the whole batch, no clipping) or ``ddqn``.
      worlds: ``NAME[:AGENTS[:INSTANCES]]`` entries trained together in every update.
      worlds_per_entry: parallel instances of an entry that gives none.
      num_timesteps: agent-steps of experience to collect.
      num_beams: lidar beams (1081 is the UST-20LX).
      max_steps: steps before an agent-episode times out.
      learning_rate, discounting, gae_lambda, clipping_epsilon, unroll_length, minibatch_size: Table 1.
      num_updates_per_batch: PPO epochs over each batch.
      entropy_cost: entropy bonus.
      compute_dtype: arithmetic of the networks' torsos, ``float32`` (the paper) or ``bfloat16``
        (parameters, heads and losses stay float32; about half the SGD time on a GPU).
      success_target: stop once the mean over the trained worlds of each world's success rate
        (over the last ``success_window`` updates) reaches this; the paper stops ``known`` at 0.995.
        ``None`` trains for ``num_timesteps``.
      success_window: updates pooled for ``success_target``.
      env_overrides: environment config overrides for every trained world, dotted keys (e.g.
        ``{"dynamics": "wheeled", "randomize.enabled": true}``: training under domain randomization).
      init_from: a run or shipped-policy directory whose observation normaliser and policy (and
        value network, when it has one) start this run instead of fresh weights: fine-tuning, e.g.
        on more worlds or under wheeled dynamics. The optimizer starts fresh; a resumed run
        continues its own checkpoint and ignores this.
      seed: the run's seed.
      out: output directory.
    """

    preset: str = "custom"
    algo: str = "ppo"
    worlds: tuple[str, ...] = ("tube",)
    worlds_per_entry: int = 16
    num_timesteps: int = 1_000_000
    num_beams: int = 1081
    max_steps: int = 500
    learning_rate: float = 3e-4
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    unroll_length: int = 64
    minibatch_size: int = 4096
    num_updates_per_batch: int = 4
    entropy_cost: float = 1e-3
    compute_dtype: str = "float32"
    num_evals: int = 10
    success_target: float | None = None
    success_window: int = 10
    env_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    init_from: str | None = None
    seed: int = 0
    out: str = "runs/custom"

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1)


PRESETS: dict[str, dict[str, Any]] = {
    # CPU, about a minute: tube with a short scan, small batches.
    "smoke": dict(
        worlds=("tube:2:32",),
        num_timesteps=64 * 64 * 12,
        num_beams=64,
        max_steps=200,
        unroll_length=16,
        minibatch_size=256,
        num_updates_per_batch=2,
        num_evals=4,
    ),
    # The paper's algorithm comparison worlds.
    "compare": dict(
        worlds=("tube:2:256", "room:5:128", "four_rooms:12:64"), num_timesteps=50_000_000
    ),
    # Train on tube, room and four rooms only (Table 4 evaluates hall and roblab unseen).
    "generalize": dict(
        worlds=("tube:2:256", "room:5:128", "four_rooms:12:64"), num_timesteps=200_000_000
    ),
    # All known worlds of Table 3 in parallel.
    "known": dict(
        worlds=(
            "tube:2:128",
            "room:5:64",
            "four_rooms:12:32",
            "hall:16:32",
            "roblab:14:32",
            "swap:16:32",
            "intersection:8:32",
            "intersection:16:32",
            "bottleneck:4:64",
            "bottleneck:8:32",
            "constriction:8:32",
        ),
        num_timesteps=2_000_000_000,
        success_target=0.995,
    ),
}
ALGOS = ("ppo", "a2c", "ddqn")


def make_config(preset: str, **overrides: Any) -> TrainConfig:
    """The :class:`TrainConfig` of a preset with overrides (unknown preset -> ConfigError)."""
    if preset not in PRESETS:
        raise ConfigError("preset", f"unknown preset {preset!r} (one of {', '.join(PRESETS)})")
    values = dict(PRESETS[preset], preset=preset, out=f"runs/{preset}")
    values.update({k: v for k, v in overrides.items() if v is not None})
    cfg = TrainConfig(**values)
    if cfg.algo not in ALGOS:
        raise ConfigError("algo", f"unknown algorithm {cfg.algo!r} (one of {', '.join(ALGOS)})")
    from mjnav.learn.networks import COMPUTE_DTYPES

    if cfg.compute_dtype not in COMPUTE_DTYPES:
        raise ConfigError(
            "compute_dtype",
            f"unknown dtype {cfg.compute_dtype!r} (one of {', '.join(COMPUTE_DTYPES)})",
        )
    if cfg.success_target is not None and not 0.0 < cfg.success_target <= 1.0:
        raise ConfigError("success_target", f"must be in (0, 1], got {cfg.success_target}")
    return cfg


def _as_config_value(v: Any) -> Any:
    # JSON turns tuples (the randomization ranges) into lists; the env config holds tuples.
    return tuple(v) if isinstance(v, list) else v


# TrainConfig fields that ``--set`` may change (the others have their own options or are derived).
_SETTABLE = (
    "worlds_per_entry",
    "num_beams",
    "max_steps",
    "learning_rate",
    "discounting",
    "gae_lambda",
    "clipping_epsilon",
    "unroll_length",
    "minibatch_size",
    "num_updates_per_batch",
    "entropy_cost",
    "success_target",
    "success_window",
)


def parse_config_override(text: str) -> tuple[str, Any]:
    """``FIELD=VALUE`` for a :class:`TrainConfig` hyperparameter (``learning_rate=1e-4``), typed
    like the field's default; a wrong field or value raises ConfigError naming it."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ConfigError("set", f"expected FIELD=VALUE, got {text!r}")
    if key not in _SETTABLE:
        raise ConfigError(
            "set", f"unknown or fixed field {key!r} (settable: {', '.join(_SETTABLE)})"
        )
    default = getattr(TrainConfig(), key)
    want = int if isinstance(default, int) else float
    if key == "success_target" and value.lower() in ("none", "null"):
        return key, None
    try:
        number = float(value)
        if want is int and number != int(number):
            raise ValueError
        return key, want(number)
    except ValueError:
        raise ConfigError(f"set.{key}", f"expected {want.__name__}, got {value!r}") from None


def parse_env_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line; VALUE is read as JSON when it parses (numbers, booleans,
    lists), else kept as a string (``dynamics=wheeled``)."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ConfigError("env", f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def build_batch_env(cfg: TrainConfig, action_space: str = "continuous") -> AgentBatchEnv:
    """The training batch of ``cfg.worlds``."""
    slots = []
    for entry in cfg.worlds:
        name, agents, worlds = parse_world_spec(entry, cfg.worlds_per_entry)
        env = make_env(
            name,
            agents,
            config_overrides={
                "lidar.num_beams": cfg.num_beams,
                "max_steps": cfg.max_steps,
                "action_space": action_space,
                **{k: _as_config_value(v) for k, v in cfg.env_overrides.items()},
            },
        )
        slots.append(WorldSlot(env, worlds))
    return AgentBatchEnv(slots)


def _ppo_kwargs(cfg: TrainConfig, num_envs: int) -> dict[str, Any]:
    """Map Table 1 onto brax's PPO arguments for ``num_envs`` agents in the batch."""
    seqs_per_minibatch = max(1, cfg.minibatch_size // cfg.unroll_length)
    batch_size = min(seqs_per_minibatch, num_envs)
    if num_envs % batch_size:
        raise ConfigError(
            "minibatch_size",
            f"{num_envs} agents in the batch are not a multiple of {batch_size} sequences",
        )
    num_minibatches = num_envs // batch_size
    kw = dict(
        num_envs=num_envs,
        unroll_length=cfg.unroll_length,
        batch_size=batch_size,
        num_minibatches=num_minibatches,
        num_updates_per_batch=cfg.num_updates_per_batch,
        learning_rate=cfg.learning_rate,
        discounting=cfg.discounting,
        gae_lambda=cfg.gae_lambda,
        clipping_epsilon=cfg.clipping_epsilon,
        entropy_cost=cfg.entropy_cost,
    )
    if cfg.algo == "a2c":
        # A2C through the same machinery: one gradient step on the whole batch, no clipping.
        kw.update(
            batch_size=num_envs, num_minibatches=1, num_updates_per_batch=1, clipping_epsilon=1e9
        )
    return kw


def train_ppo(
    cfg: TrainConfig, progress: Callable[[int, dict[str, float]], None] | None = None
) -> tuple[Any, dict[str, Any], list[dict[str, float]], AgentBatchEnv]:
    """Train with Brax PPO (or A2C) on ``cfg``; returns (params, network spec, curve, batch env)."""
    _brax_compat()
    from brax.training.agents.ppo import train as ppo

    from mjnav.learn.networks import default_network_spec, network_factory_from_spec

    env = build_batch_env(cfg)
    spec = default_network_spec(cfg.num_beams, 4, "continuous", cfg.compute_dtype)
    records: list[dict[str, float]] = []
    t0 = time.time()

    def progress_fn(step: int, metrics: dict[str, Any]) -> None:
        rec = {"step": int(step), "wall_s": time.time() - t0}
        rec.update({k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0})
        records.append(rec)
        if progress is not None:
            progress(step, rec)

    make_inference, params, _ = ppo.train(
        env,
        num_timesteps=cfg.num_timesteps,
        wrap_env=False,
        episode_length=cfg.max_steps,
        normalize_observations=True,
        normalize_observations_std_eps=1e-2,
        bootstrap_on_timeout=True,
        network_factory=network_factory_from_spec(spec),
        seed=cfg.seed,
        num_evals=cfg.num_evals,
        run_evals=False,
        progress_fn=progress_fn,
        **_ppo_kwargs(cfg, env.num_envs),
    )
    del make_inference
    return params, spec, records, env


def make_policy(
    spec: dict[str, Any], params: Any, observation_size: int, deterministic: bool = True
):
    """A policy ``(obs [A, D], rng) -> action`` from saved PPO ``params`` and its network ``spec``."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    from mjnav.learn.networks import network_factory_from_spec

    factory = network_factory_from_spec(spec)
    nets = factory(observation_size, 2, preprocess_observations_fn=running_statistics.normalize)
    inference = ppo_networks.make_inference_fn(nets)(params, deterministic=deterministic)

    def policy(obs: jax.Array, rng: jax.Array) -> jax.Array:
        return inference(obs, rng)[0]

    return policy


def save_run(
    out: str | Path,
    cfg: TrainConfig,
    params: Any,
    spec: dict[str, Any],
    records: list[dict[str, float]] | None,
    env: AgentBatchEnv | None = None,
) -> Path:
    """Write params (msgpack), network spec, resolved config, curve and world MJCFs into ``out``."""
    from flax import serialization

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "params.msgpack.tmp"
    tmp.write_bytes(serialization.to_bytes(jax.device_get(params)))
    tmp.replace(out / "params.msgpack")  # atomic: never a half-written file
    (out / "network.json").write_text(json.dumps(spec, indent=1))
    (out / "config.json").write_text(cfg.to_json())
    if records is not None:  # None: the caller appends its own curve
        (out / "progress.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    if env is not None:
        # Each trained world as MJCF, so it can be reopened in the MuJoCo viewer.
        for slot in env.slots:
            e = slot.env
            name = f"world_{e.world.name}_{e.num_agents}.xml"
            (out / name).write_text(e.export_spec().to_xml())
    return out


def load_run(path: str | Path) -> tuple[TrainConfig, dict[str, Any], Any]:
    """Read a saved run (``save_run``'s directory): (config, network spec, params).

    Raises:
      MjnavError: a file is missing or cannot be read (names the file).
    """
    from flax import serialization

    from mjnav.learn.networks import network_factory_from_spec

    path = Path(path)
    if not path.is_dir():
        raise MjnavError(f"{path}: policy directory not found")
    files = {}
    # A training run holds params.msgpack (normalizer, policy, value); a shipped policy
    # (ship_policy) only policy.msgpack (normalizer, policy), which is all acting needs.
    weights = "params.msgpack" if (path / "params.msgpack").is_file() else "policy.msgpack"
    for name in ("config.json", "network.json", weights):
        f = path / name
        if not f.is_file():
            raise MjnavError(
                f"{f}: missing (a policy directory holds config.json, network.json and "
                "params.msgpack or policy.msgpack)"
            )
        files[name] = f
    try:
        cfg_dict = json.loads(files["config.json"].read_text())
        cfg_dict["worlds"] = tuple(cfg_dict.get("worlds", ()))
        cfg = TrainConfig(**cfg_dict)
        spec = json.loads(files["network.json"].read_text())
    except (json.JSONDecodeError, TypeError) as e:
        raise MjnavError(f"{path}: corrupt run files: {e}") from None
    factory = network_factory_from_spec(spec)
    obs_size = spec.get("frames", 4) * (spec.get("num_beams", cfg.num_beams) + 5)
    template = _param_template(factory, obs_size)
    if weights == "policy.msgpack":
        template = template[:2]
    try:
        params = serialization.from_bytes(template, files[weights].read_bytes())
    except Exception as e:  # msgpack raises several types for corrupt or mismatched data
        raise MjnavError(
            f"{files[weights]}: cannot be read as this network's params: {e}"
        ) from None
    return cfg, spec, params


def _load_config(run: Path) -> TrainConfig:
    d = json.loads((run / "config.json").read_text())
    d["worlds"] = tuple(d.get("worlds", ()))
    return TrainConfig(**d)


def _load_spec(run: Path) -> dict[str, Any]:
    return json.loads((run / "network.json").read_text())


def ship_policy(run: str | Path, dest: str | Path, card: dict[str, Any] | None = None) -> Path:
    """Copy a run's acting part into ``dest``: config, network spec, ``policy.msgpack`` (normalizer
    and policy, no value network: half the size) and ``card.json`` (where it came from).

    The card holds ``card`` plus the run's last curve record (agent-steps, wall time, success).
    """
    from flax import serialization

    run, dest = Path(run), Path(dest)
    if not (run / "params.msgpack").is_file() and (run / "checkpoints").is_dir():
        # A run still training (or stopped early): its latest checkpoint (the run is not touched).
        from mjnav.learn.ppo import params_from_checkpoint

        try:
            cfg, spec = _load_config(run), _load_spec(run)
        except (OSError, json.JSONDecodeError, TypeError) as e:
            raise MjnavError(f"{run}: corrupt run files: {e}") from None
        from mjnav.learn.ppo import _checkpointer

        upto = _checkpointer(run / "checkpoints").latest_step()
        params = params_from_checkpoint(run, upto)
    else:
        cfg, spec, params = load_run(run)
        upto = None
    dest.mkdir(parents=True, exist_ok=True)
    tmp = dest / "policy.msgpack.tmp"
    tmp.write_bytes(serialization.to_bytes(jax.device_get(tuple(params[:2]))))
    tmp.replace(dest / "policy.msgpack")
    (dest / "network.json").write_text(json.dumps(spec, indent=1))
    (dest / "config.json").write_text(cfg.to_json())
    info: dict[str, Any] = {"source_run": str(run)}
    curve = run / "progress.jsonl"
    if curve.is_file():
        recs = [json.loads(ln) for ln in curve.read_text().splitlines() if ln.strip()]
        if upto is not None:  # the record of the checkpoint shipped
            recs = [r for r in recs if r.get("update", 0) <= upto]
            info["checkpoint"] = upto
        if recs:
            last = recs[-1]
            keep = ("update", "agent_steps", "time/wall_s", "episode/goal_rate")
            info["last_update"] = {
                k: v for k, v in last.items() if k in keep or k.startswith(("world/", "success/"))
            }
    info.update(card or {})
    (dest / "card.json").write_text(json.dumps(info, indent=1))
    return dest


def _param_template(factory: Callable[..., Any], obs_size: int) -> Any:
    """Abstract (normalizer, policy, value) params of the network, for deserialisation."""
    from brax.training.acme import running_statistics, specs

    nets = factory(obs_size, 2, preprocess_observations_fn=running_statistics.normalize)
    key = jax.random.PRNGKey(0)
    normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    return (normalizer, nets.policy_network.init(key), nets.value_network.init(key))


__all__ = [
    "AgentBatchEnv",
    "PRESETS",
    "TrainConfig",
    "WorldSlot",
    "build_batch_env",
    "make_config",
    "load_run",
    "make_policy",
    "save_run",
    "ship_policy",
    "train_ppo",
]
