"""Resumable multi-agent PPO / A2C on Brax's PPO pieces, with Orbax checkpoints and TensorBoard.

``brax.training.agents.ppo.train`` restores only network parameters from a checkpoint, not the optimizer
state, the step count or the RNG, so a run interrupted with ``kill -9`` could not continue exactly. This
loop keeps Brax's parts (its PPO networks and loss ``compute_ppo_loss`` with truncation handling, its
``generate_unroll``, ``gradient_update_fn`` and running observation statistics) and owns the outer loop:

* one jitted ``update(state, env_state) -> (state, env_state, metrics)``: an unroll of ``unroll_length``
  steps of every agent of the :class:`~mjnav.learn.training.AgentBatchEnv`, timeouts bootstrapped with the value
  of the timed-out state (as Brax's ``bootstrap_on_timeout``), normaliser update, then
  ``num_updates_per_batch`` epochs over shuffled minibatches;
* the whole :class:`TrainState` (params, optimizer state, normaliser, agent-step count, RNG) saved with
  Orbax every ``checkpoint_every`` updates; Orbax writes into a temporary directory and renames it when
  complete, so a crash never leaves a half-written checkpoint, and ``resume`` restores the latest one.
  The environment state is not saved: a resumed run resets its worlds with a key from the saved RNG.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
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
from mjnav.learn.networks import default_network_spec, network_factory_from_spec
from mjnav.learn.training import AgentBatchEnv, TrainConfig, _ppo_kwargs, build_batch_env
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
    kw = _ppo_kwargs(cfg, num_envs)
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
    spec = default_network_spec(cfg.num_beams, 4, "continuous", cfg.compute_dtype)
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


def _build_trainer(cfg: TrainConfig, env: AgentBatchEnv):
    spec, nets, optimizer, _, grad_step = make_learner(cfg, env)
    n_mb, epochs, per_mb, _ = _sizes(cfg, env.num_envs)
    make_policy = ppo_networks.make_inference_fn(nets, compute_value=True)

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

    def sgd_epoch(carry, _, data, normalizer_params):
        opt_state, params, key = carry
        key, k_perm, k_loss = jax.random.split(key, 3)
        perm = jax.random.permutation(k_perm, env.num_envs)
        shuffled = jax.tree.map(lambda x: x[perm].reshape((n_mb, per_mb) + x.shape[1:]), data)

        def minibatch(carry, mb):
            opt_state, params, k = carry
            k, k_mb = jax.random.split(k)
            (_, metrics), params, opt_state = grad_step(
                params, normalizer_params, mb, k_mb, optimizer_state=opt_state
            )
            return (opt_state, params, k), metrics

        (opt_state, params, _), metrics = jax.lax.scan(
            minibatch, (opt_state, params, k_loss), shuffled
        )
        return (opt_state, params, key), metrics

    def update(state: TrainState, env_state):
        rng, k_unroll, k_sgd = jax.random.split(state.rng, 3)
        policy = make_policy((state.normalizer_params, state.params.policy, state.params.value))
        env_state, data = acting.generate_unroll(
            env,
            env_state,
            policy,
            k_unroll,
            cfg.unroll_length,
            extra_fields=("truncation", "time_out", "outcome", "terms"),
        )
        # [T, N, ...] -> [N, T, ...]: one sequence per agent.
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)
        extras = data.extras["state_extras"]
        # Timeouts bootstrap: add gamma * V(s) at the truncated step (Brax's bootstrap_on_timeout).
        value = data.extras["policy_extras"]["value"]
        data = data._replace(reward=data.reward + cfg.discounting * extras["time_out"] * value)
        normalizer_params = running_statistics.update(state.normalizer_params, data.observation)
        (opt_state, params, _), loss_metrics = jax.lax.scan(
            functools.partial(sgd_epoch, data=data, normalizer_params=normalizer_params),
            (state.optimizer_state, state.params, k_sgd),
            None,
            length=epochs,
        )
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
        new_state = TrainState(
            params=params,
            optimizer_state=opt_state,
            normalizer_params=normalizer_params,
            env_steps=state.env_steps + cfg.unroll_length * env.num_envs,
            rng=rng,
        )
        return new_state, env_state, metrics

    # init is jitted too: its outputs are then arrays of the types update returns (the normaliser's
    # python-float std_eps would otherwise become an array after the first update and recompile it).
    return env, spec, nets, jax.jit(init), jax.jit(update, donate_argnums=(1,))


def start_from_policy(state: TrainState, spec: dict[str, Any], source: str | Path) -> TrainState:
    """``state`` with the normaliser and policy (and value, if saved) of the run or policy ``source``.

    The optimizer state is kept as initialised (Adam's moments are zero whatever the weights).
    Leaves are cast to the dtypes of ``state`` so the jitted update does not recompile.

    Raises:
      ConfigError: ``source``'s network differs from ``spec`` (beams, frames, action space, ...).
      MjnavError: ``source`` is not a readable run or policy directory.
    """
    from mjnav.learn.training import load_run

    _, source_spec, loaded = load_run(source)
    # Keys an older spec lacks take today's defaults; the arithmetic dtype is not part of the
    # weights (a float32 policy may fine-tune in bfloat16).
    base = default_network_spec()
    source_spec, spec = {**base, **source_spec}, {**base, **spec}
    differ = {
        k: (source_spec.get(k), spec.get(k))
        for k in set(spec) | set(source_spec)
        if k != "compute_dtype" and source_spec.get(k) != spec.get(k)
    }
    if differ:
        detail = ", ".join(f"{k}: {a!r} there, {b!r} here" for k, (a, b) in sorted(differ.items()))
        raise ConfigError("init_from", f"{source}: network differs from this run's ({detail})")

    def like(ref: Any, new: Any) -> Any:
        return jax.tree.map(lambda r, x: jnp.asarray(x, r.dtype).reshape(r.shape), ref, new)

    params = state.params.replace(policy=like(state.params.policy, loaded[1]))
    if len(loaded) > 2:
        params = params.replace(value=like(state.params.value, loaded[2]))
    return state.replace(params=params, normalizer_params=like(state.normalizer_params, loaded[0]))


def shard_over_devices(state: TrainState, env_state: Any, env: AgentBatchEnv, devices=None):
    """Spread the agent batch over every local device (data parallel); replicate the train state.

    The environment state is sharded along its leading axis (agents, or world instances inside each
    world slot) and the jitted update is partitioned by XLA accordingly, so one program runs on 1 or
    k devices and a checkpoint (replicated state) resumes on any count. Returns
    ``(state, env_state, k)``.

    Raises:
      ConfigError: the agents, or some world's instance count, do not divide by the device count.
    """
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = list(devices or jax.local_devices())
    k = len(devices)
    if k == 1:
        return state, env_state, 1
    if env.num_envs % k:
        raise ConfigError("worlds", f"{env.num_envs} agents do not divide over {k} devices")
    for slot in env.slots:
        if slot.num_worlds % k:
            raise ConfigError(
                "worlds",
                f"{slot.label}: {slot.num_worlds} instances do not divide over {k} devices",
            )
    mesh = Mesh(np.asarray(devices), ("batch",))
    split, whole = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())
    env_state = jax.tree.map(
        lambda x: jax.device_put(x, split if x.ndim and x.shape[0] % k == 0 else whole), env_state
    )
    return jax.device_put(state, whole), env_state, k


def _checkpointer(directory: Path):
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(
        directory.resolve(), options=ocp.CheckpointManagerOptions(max_to_keep=3, create=True)
    )


def train(
    cfg: TrainConfig,
    *,
    resume: bool = False,
    checkpoint_every: int = 10,
    time_limit_s: float | None = None,
    log: Callable[[str], None] = print,
    progress_bar: bool = True,
) -> tuple[TrainState, dict[str, Any], list[dict[str, float]]]:
    """Run (or resume) PPO/A2C for ``cfg.num_timesteps`` agent-steps; returns (state, spec, curve).

    Stops early once ``cfg.success_target`` is met (see :class:`~mjnav.learn.training.SuccessTracker`) or
    after ``time_limit_s`` seconds of this process (a checkpoint is written either way, so
    ``resume`` continues a time-limited run).

    Writes into ``cfg.out``: ``config.json``, ``network.json``, ``checkpoints/`` (Orbax, the last 3),
    ``progress.jsonl`` (one line per update, appended), ``tb/`` (TensorBoard scalars) and the final
    ``params.msgpack`` (the brax ``(normalizer, policy, value)`` tuple, as :func:`training.save_run`).
    """
    import orbax.checkpoint as ocp
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    from mjnav.learn.training import save_run

    out = Path(cfg.out)
    if (out / "config.json").exists() and not resume:
        raise ConfigError("out", f"{out} already holds a run; pass --resume to continue it")
    if resume and not (out / "config.json").exists():
        raise ConfigError("out", f"{out} holds no run to resume")
    if resume:
        saved = json.loads((out / "config.json").read_text())
        if saved.get("worlds") is not None and tuple(saved["worlds"]) != tuple(cfg.worlds):
            raise ConfigError(
                "worlds", f"the run in {out} trained on {saved['worlds']}, not {cfg.worlds}"
            )
        # A resume continues the same optimisation: only the budget and the stopping rule may
        # change (a silently different learning rate would make the curve a different run).
        now = json.loads(cfg.to_json())
        # init_from only chose the starting weights; the checkpoint holds the current ones.
        free = (
            "out",
            "num_timesteps",
            "num_evals",
            "success_target",
            "success_window",
            "init_from",
        )
        changed = sorted(k for k in now if k not in free and k in saved and saved[k] != now[k])
        if changed:
            detail = ", ".join(f"{k}: {saved[k]!r} there, {now[k]!r} now" for k in changed)
            raise ConfigError("resume", f"{out}/config.json differs ({detail})")
        if cfg.init_from is None and saved.get("init_from"):
            # Keep the provenance in the config.json rewritten below.
            cfg = dataclasses.replace(cfg, init_from=saved["init_from"])
    env, spec, _, init, update = make_trainer(cfg)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(cfg.to_json())
    (out / "network.json").write_text(json.dumps(spec, indent=1))
    manager = _checkpointer(out / "checkpoints")

    state = init(jax.random.PRNGKey(cfg.seed))
    if resume and manager.latest_step() is not None:
        step = manager.latest_step()
        try:
            state = manager.restore(step, args=ocp.args.StandardRestore(state))
        except Exception as e:  # shape mismatch, corrupt files: one clear line for the user
            raise MjnavError(
                f"{out}/checkpoints/{step}: cannot restore into this network: {e}"
            ) from None
        log(f"resumed from update {step} at {int(state.env_steps):,} agent-steps")
        _truncate_curve(out / "progress.jsonl", step)
    elif cfg.init_from:
        state = start_from_policy(state, spec, cfg.init_from)
        log(f"policy and normaliser start from {cfg.init_from}")
    per_update = cfg.unroll_length * env.num_envs
    done_updates = int(state.env_steps) // per_update
    rng_env = jax.random.fold_in(state.rng, 7)
    env_state = jax.jit(env.reset)(jax.random.split(rng_env, env.num_envs))
    state, env_state, n_dev = shard_over_devices(state, env_state, env)
    if n_dev > 1:
        log(f"data-parallel over {n_dev} devices: {env.num_envs // n_dev} agents each")
    # How this session split the batch (a resumed run may use another device count).
    with (out / "devices.jsonl").open("a") as f:
        split = {s.label: s.num_worlds // n_dev for s in env.slots}
        rec = {"devices": n_dev, "platform": jax.default_backend(), "from_update": done_updates}
        f.write(
            json.dumps({**rec, "agents_per_device": env.num_envs // n_dev, "worlds": split}) + "\n"
        )

    total_updates = max(1, -(-cfg.num_timesteps // per_update))
    writer = SummaryWriter(str(out / "tb"))
    records: list[dict[str, float]] = []
    bar = tqdm(
        total=total_updates * per_update,
        initial=done_updates * per_update,
        unit="agent-step",
        unit_scale=True,
        disable=not progress_bar,
        dynamic_ncols=True,
    )
    tracker = SuccessTracker([s.label for s in env.slots], cfg.success_window)
    wall_before = 0.0
    if done_updates:  # carry the curve's wall clock and the criterion's window over a resume
        for rec in _read_curve(out / "progress.jsonl"):
            wall_before = rec.get("time/wall_s", wall_before)
            tracker.add(rec)
    t_start = t_last = time.time()
    stop_reason = "num_timesteps reached"
    with (out / "progress.jsonl").open("a") as curve:
        for u in range(done_updates, total_updates):
            state, env_state, metrics = update(state, env_state)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            now = time.time()
            metrics["perf/agent_steps_per_s"] = per_update / max(now - t_last, 1e-9)
            metrics["time/wall_s"] = wall_before + now - t_start
            t_last = now
            tracker.add(metrics)
            metrics.update(tracker.metrics())
            steps = int(state.env_steps)
            rec = {"update": u + 1, "agent_steps": steps, **metrics}
            records.append(rec)
            curve.write(json.dumps(rec) + "\n")
            curve.flush()
            for k, v in metrics.items():
                writer.add_scalar(k, v, steps)
            bar.update(per_update)
            bar.set_postfix(
                success=f"{metrics['episode/goal_rate']:.3f}",
                worlds=f"{metrics['success/mean_over_worlds']:.3f}",
            )
            stop = None
            if cfg.success_target is not None and tracker.reached(cfg.success_target):
                stop = f"success target {cfg.success_target} reached"
            elif time_limit_s is not None and now - t_start >= time_limit_s:
                stop = f"time limit of {time_limit_s:.0f} s reached"
            if stop or (u + 1) % checkpoint_every == 0 or u + 1 == total_updates:
                manager.save(u + 1, args=ocp.args.StandardSave(state))
                manager.wait_until_finished()
            if stop:
                stop_reason = stop
                break
    bar.close()
    log(f"stopped after {int(state.env_steps):,} agent-steps: {stop_reason}")
    writer.close()
    params = (state.normalizer_params, state.params.policy, state.params.value)
    save_run(out, cfg, params, spec, None, env)
    return state, spec, records


class SuccessTracker:
    """The paper's stopping criterion: the mean over worlds of each world's success rate.

    Each world's rate pools the goals and ended agent-episodes of its last ``window`` updates
    (``world/<label>/goals`` and ``world/<label>/ended`` of the update metrics); a world with no
    ended episode in the window counts as 0, so the criterion never passes on no evidence.
    """

    def __init__(self, labels: list[str], window: int) -> None:
        if window < 1:
            raise ConfigError("success_window", f"must be at least 1, got {window}")
        self.labels = list(labels)
        self._hist: dict[str, collections.deque] = {
            k: collections.deque(maxlen=window) for k in self.labels
        }

    def add(self, metrics: dict[str, float]) -> None:
        """Add one update's metrics (missing worlds add nothing)."""
        for k in self.labels:
            if f"world/{k}/ended" in metrics:
                self._hist[k].append((metrics[f"world/{k}/goals"], metrics[f"world/{k}/ended"]))

    def rates(self) -> dict[str, float]:
        """Each world's success rate over the window (0 where nothing ended)."""
        out = {}
        for k, h in self._hist.items():
            ended = sum(e for _, e in h)
            out[k] = sum(g for g, _ in h) / ended if ended else 0.0
        return out

    def mean(self) -> float:
        r = self.rates()
        return float(np.mean(list(r.values()))) if r else 0.0

    def reached(self, target: float) -> bool:
        return self.mean() >= target

    def metrics(self) -> dict[str, float]:
        """``world/<label>/goal_rate`` (windowed) and ``success/mean_over_worlds``."""
        m = {f"world/{k}/goal_rate": v for k, v in self.rates().items()}
        m["success/mean_over_worlds"] = self.mean()
        return m


def _read_curve(path: Path) -> list[dict[str, Any]]:
    """The records of a ``progress.jsonl`` (a line cut by a crash is skipped)."""
    if not path.exists():
        return []
    recs = []
    for line in path.read_text().splitlines():
        try:
            recs.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return recs


def _truncate_curve(path: Path, last_update: int) -> None:
    """Drop curve lines written after the checkpoint a run resumes from (they are recomputed)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["update"] <= last_update:
                keep.append(line)
        except (json.JSONDecodeError, KeyError):
            continue  # a line cut by the crash
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(k + "\n" for k in keep))
    tmp.replace(path)


def final_success(records: list[dict[str, float]], last: int = 5) -> float:
    """Mean success rate over the last ``last`` updates of a curve."""
    vals = [r["episode/goal_rate"] for r in records[-last:] if r.get("episode/ended", 0) > 0]
    return float(np.mean(vals)) if vals else float("nan")


def params_from_checkpoint(run: str | Path, step: int | None = None) -> tuple[Any, Any, Any]:
    """``(normalizer, policy, value)`` params of a run's Orbax checkpoint (default: the latest).

    For runs still training or stopped before their final ``params.msgpack``; the checkpoint is
    read without building the environment (the network spec gives the structure).
    """
    import orbax.checkpoint as ocp
    from flax import serialization

    from mjnav.learn.training import _param_template

    run = Path(run)
    try:
        spec = json.loads((run / "network.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise MjnavError(f"{run}/network.json: cannot be read ({e})") from None
    manager = _checkpointer(run / "checkpoints")
    step = manager.latest_step() if step is None else step
    if step is None:
        raise MjnavError(f"{run}/checkpoints: no checkpoint")
    try:
        raw = manager.restore(step, args=ocp.args.StandardRestore())
        template = _param_template(
            network_factory_from_spec(spec), spec.get("frames", 4) * (spec["num_beams"] + 5)
        )
        return (
            serialization.from_state_dict(template[0], raw["normalizer_params"]),
            serialization.from_state_dict(template[1], raw["params"]["policy"]),
            serialization.from_state_dict(template[2], raw["params"]["value"]),
        )
    except Exception as e:  # corrupt or foreign checkpoint: one line naming it
        raise MjnavError(f"{run}/checkpoints/{step}: cannot be read as this network: {e}") from None
