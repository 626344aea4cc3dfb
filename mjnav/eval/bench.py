"""Throughput benchmark of the environment under random actions, optionally against a peer.

Method (the same for mjnav and its peer): build the environment, ``vmap`` its reset over
``num_worlds`` keys, then time one jitted ``lax.scan`` of ``steps`` batched steps whose actions
are drawn inside the scan. Every step's observations and rewards are folded into a checksum that
the scan returns and that is blocked on, so XLA cannot drop any of the work. Compilation is timed
apart (``jit(f).lower(...).compile()``), then the first call, then ``repeats`` steady-state calls,
each continuing from the state the previous one returned; their median is the reported time.

Rates: ``agent_steps_per_s = num_worlds * num_agents * steps / time``, ``world_steps_per_s =
num_worlds * steps / time`` and ``ms_per_step``, milliseconds per batched step (all worlds).

Peers:
  ``"jaxnav"``: JaxMARL's JaxNav (``jaxmarl==0.2.0``, the ``peer`` extra), at the same agent
  count, beam count, field of view and robot limits, the same number of worlds and the same scan
  method. Its step is JaxMARL's public ``step``, which computes a whole reset every step for its
  auto-reset, as its training loops do (about 3x the cost of ``step_env`` alone, which
  ``peer_autoreset=False`` times instead). JaxNav keeps its own world (a random 11 x 11 m
  occupancy grid), its 0.5 m square robots, and its sample-based lidar (a beam is point-tested
  every ``lidar_range_resolution`` = 0.05 m up to its ``lidar_max_range``, 6 m by default, so its
  cost grows with range; ``peer_lidar_range`` sets another range).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import json
import os
import platform
import statistics
import time
import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.errors import ConfigError, MjnavError
from mjnav.eval.progress import Emit, Progress
from mjnav.eval.schema import stamp
from mjnav.eval.stats import rounded

PEERS = ("jaxnav",)

# The README's line for the peer extra; the error of a missing peer repeats it word for word.
PEER_INSTALL = ".venv/bin/pip install -c constraints.txt '.[peer]'"

# A batched rollout holds the state it steps from, the state it steps to, and step temporaries
# of about the same size again: the estimate is this many copies of the batched state.
STATE_COPIES = 3

# JaxNav's sample spacing along a beam (m), its default.
_JAXNAV_RANGE_RESOLUTION = 0.05

StepFn = Callable[[Any, jax.Array], tuple[Any, jax.Array]]


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _tree_checksum(*trees: Any) -> jax.Array:
    """Sum of every floating/integer leaf of ``trees`` as one float32 scalar."""
    total = jnp.zeros((), jnp.float32)
    for leaf in jax.tree.leaves(trees):
        total = total + jnp.sum(jnp.asarray(leaf, jnp.float32))
    return total


def _measure(
    reset: Callable[[jax.Array], Any],
    step: StepFn,
    *,
    num_worlds: int,
    num_agents: int,
    steps: int,
    repeats: int,
    seed: int,
    label: str = "mjnav",
    progress: Emit | None = None,
) -> dict[str, Any]:
    """Time a random-action rollout of a batched environment.

    Args:
      reset: ``keys [W] -> batched state`` (already vmapped).
      step: ``(batched state, key) -> (batched state, checksum scalar)``; draws its own actions
        from ``key`` and folds the step's outputs into the checksum.
      num_worlds, num_agents, steps: the batch shape, for the rates.
      repeats: steady-state runs; the median is reported.
      seed: PRNG seed.
      label, progress: a line per phase (compile, first call, timed runs) goes to ``progress``.

    Returns:
      Timings (seconds) and rates; ``checksum`` is the last run's (finite unless the env blew up).
    """
    key_reset, key_roll = jax.random.split(jax.random.PRNGKey(seed))
    reset_keys = jax.random.split(key_reset, num_worlds)

    t0 = time.perf_counter()
    state = jax.block_until_ready(jax.jit(reset)(reset_keys))
    reset_s = time.perf_counter() - t0

    def rollout(state: Any, key: jax.Array) -> tuple[Any, jax.Array]:
        def body(carry: tuple[Any, jax.Array], k: jax.Array) -> tuple[tuple[Any, jax.Array], None]:
            s, acc = carry
            s, c = step(s, k)
            return (s, acc + c), None

        keys = jax.random.split(key, steps)
        (state, acc), _ = jax.lax.scan(body, (state, jnp.zeros((), jnp.float32)), keys)
        return state, acc

    t0 = time.perf_counter()
    compiled = jax.jit(rollout).lower(state, key_roll).compile()
    compile_s = time.perf_counter() - t0

    run_keys = jax.random.split(key_roll, repeats + 1)
    t0 = time.perf_counter()
    state, acc = jax.block_until_ready(compiled(state, run_keys[0]))
    first_call_s = time.perf_counter() - t0
    if progress is not None:
        progress(
            f"{label}: reset {reset_s:.1f} s, compile {compile_s:.1f} s, first call "
            f"{first_call_s:.2f} s; timing {repeats} runs of {steps} steps "
            f"(ETA {first_call_s * repeats:.0f} s)"
        )

    times: list[float] = []
    for k in run_keys[1:]:
        t0 = time.perf_counter()
        state, acc = jax.block_until_ready(compiled(state, k))
        times.append(time.perf_counter() - t0)
    t = statistics.median(times)
    checksum = float(acc)
    return {
        "reset_s": reset_s,
        "compile_s": compile_s,
        "first_call_s": first_call_s,
        "times_s": times,
        "time_s": t,
        "ms_per_step": 1e3 * t / steps,
        "world_steps_per_s": num_worlds * steps / t,
        "agent_steps_per_s": num_worlds * num_agents * steps / t,
        "checksum": checksum,
        "checksum_finite": bool(np.isfinite(checksum)),
    }


def _mjnav_fns(env: Any) -> tuple[Callable[[jax.Array], Any], StepFn]:
    """Batched reset and random-action step of a :class:`mjnav.sim.env.NavEnv`."""
    A = env.num_agents
    discrete = env.config.action_space == "discrete"
    batched_step = jax.vmap(env.step)

    def step(state: Any, key: jax.Array) -> tuple[Any, jax.Array]:
        W = state.reward.shape[0]
        if discrete:
            action = jax.random.randint(key, (W, A), 0, env.action_size)
        else:
            action = jax.random.uniform(key, (W, A, 2), minval=-1.0, maxval=1.0)
        state = batched_step(state, action)
        return state, _tree_checksum(state.obs, state.reward, state.done)

    return jax.vmap(env.reset), step


def _physics_only_env(env: Any) -> Any:
    """The same environment with the lidar cast replaced by a constant "no return" scan.

    Everything else (MJX physics substeps, 2D collisions, rewards, restarts, observation
    assembly) is kept, so ``mjnav - physics_only`` is the cost of the lidar.
    """
    from mjnav.sim.env import NavEnv

    B = env.lidar.num_beams

    class _NoLidarEnv(NavEnv):
        def scan(self, data: Any, poses: jax.Array) -> jax.Array:
            return jnp.full((poses.shape[0], B), -1.0, jnp.float32)

    overrides = {"lidar.backend": "caster"}
    return _NoLidarEnv(env.world, env.num_agents, config=env.config, config_overrides=overrides)


def _import_jaxnav() -> tuple[Any, str | None]:
    """JaxNav's class and JaxMARL's version, or a clear error naming the extra to install."""
    try:
        # JaxMARL prints about optional submodules on import; keep the benchmark's output clean.
        with contextlib.redirect_stdout(io.StringIO()):
            from jaxmarl.environments.jaxnav import JaxNav
    except ImportError as e:
        raise MjnavError(
            f"peer 'jaxnav' needs JaxMARL, which is not importable ({e}); "
            f"install it with: {PEER_INSTALL}"
        ) from None
    return JaxNav, _version("jaxmarl")


def _jaxnav_env(env: Any, lidar_range: float | None) -> tuple[Any, dict[str, Any]]:
    """A JaxNav matched to ``env`` in agents, beams, field of view and robot limits."""
    JaxNav, _ = _import_jaxnav()
    cfg = env.config
    kwargs: dict[str, Any] = dict(
        num_agents=env.num_agents,
        act_type="Continuous",
        lidar_num_beams=int(cfg.lidar.num_beams),
        # Beams span +-pi * factor: 270 degrees is 0.75 (clamped to JaxNav's full circle).
        lidar_angle_factor=min(float(cfg.lidar.fov_deg) / 360.0, 1.0),
        lidar_range_resolution=_JAXNAV_RANGE_RESOLUTION,
        max_v=float(cfg.robot.v_max),
        max_w=float(cfg.robot.w_max),
        max_v_acc=float(cfg.robot.accel_lin),
        max_w_acc=float(cfg.robot.accel_ang),
        dt=float(cfg.ctrl_dt),
        max_steps=int(cfg.max_steps),
    )
    if lidar_range is not None:
        kwargs["lidar_max_range"] = float(lidar_range)
    with contextlib.redirect_stdout(io.StringIO()):
        peer = JaxNav(**kwargs)
    resolved = dict(
        kwargs,
        lidar_max_range=float(peer.lidar_max_range),
        lidar_samples_per_beam=int(peer.lidar_ranges.shape[0]),
        rad=float(peer.rad),
        map_id="Grid-Rand-Poly",
        map_size=list(peer.map_obj.map_size),
        obs_size=int(peer.lidar_num_beams + 5),
    )
    return peer, resolved


def _jaxnav_fns(peer: Any, autoreset: bool = True) -> tuple[Callable[[jax.Array], Any], StepFn]:
    """Batched reset and random-action step of a JaxNav (v in [0, v_max], omega in +-w_max).

    ``autoreset`` uses JaxMARL's public ``step`` (``step_env`` plus a fresh ``reset``, observation
    included, every step, selected where the episode ended); otherwise ``step_env`` alone.
    """
    agents = list(peer.agents)
    A = len(agents)
    lo = jnp.array([peer.min_v, -peer.max_w], jnp.float32)
    hi = jnp.array([peer.max_v, peer.max_w], jnp.float32)
    batched_step = jax.vmap(peer.step if autoreset else peer.step_env)
    batched_reset = jax.vmap(peer.reset)

    def reset(keys: jax.Array) -> Any:
        _, state = batched_reset(keys)
        return state

    def step(state: Any, key: jax.Array) -> tuple[Any, jax.Array]:
        W = state.pos.shape[0]
        k_act, k_step = jax.random.split(key)
        act = jax.random.uniform(k_act, (W, A, 2), minval=lo, maxval=hi)
        actions = {a: act[:, i] for i, a in enumerate(agents)}
        obs, state, rew, dones, _ = batched_step(jax.random.split(k_step, W), state, actions)
        return state, _tree_checksum(obs, rew, dones)

    return reset, step


def _environment() -> dict[str, Any]:
    dev = jax.devices()[0]
    return {
        "device_kind": dev.device_kind,
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "jax_version": jax.__version__,
        "jaxlib_version": _version("jaxlib"),
        "mujoco_version": _version("mujoco"),
        "mujoco_mjx_version": _version("mujoco-mjx"),
        "brax_version": _version("brax"),
        "python_version": platform.python_version(),
    }


def free_memory() -> tuple[int | None, str]:
    """Bytes free on the default device (GPU: its allocator's limit minus what is in use; CPU:
    available host memory), and the device's name; ``None`` when it cannot be told."""
    dev = jax.devices()[0]
    try:
        stats = dev.memory_stats()
    except Exception:  # some backends do not implement it
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)), dev.device_kind
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "host"
    except (ValueError, OSError, AttributeError):
        return None, dev.device_kind


def state_bytes(env: Any, num_worlds: int) -> int:
    """Bytes of the batched state of ``num_worlds`` worlds (its shapes traced, nothing allocated)."""
    shapes = jax.eval_shape(
        lambda k: jax.vmap(env.reset)(jax.random.split(k, num_worlds)), jax.random.PRNGKey(0)
    )
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def check_memory(
    env: Any,
    num_worlds: int,
    free: int | None = None,
    device: str = "",
    option: str = "--num-worlds",
) -> int:
    """The estimated bytes of a batched rollout (``STATE_COPIES`` x the batched state), or an
    MjnavError naming the estimate when it exceeds the device's free memory (``free``: default
    :func:`free_memory`), so a too-large batch is refused instead of failing in XLA's allocator.
    ``option`` is the option that sets the count (the message names the count that fits)."""
    per_world = state_bytes(env, 1)
    need = STATE_COPIES * per_world * int(num_worlds)
    if free is None:
        free, device = free_memory()
    if free is not None and need > free:
        fits = max(1, free // (STATE_COPIES * per_world))
        raise MjnavError(
            f"{num_worlds:,} worlds need about {need / 1e9:.1f} GB ({per_world / 1e6:.3f} MB of "
            f"state per world x {STATE_COPIES} copies), but the {device or 'device'} has "
            f"{free / 1e9:.1f} GB free; use {option} {fits} or fewer"
        )
    return need


def run_bench(
    world: str,
    num_agents: int | None,
    num_worlds: int,
    steps: int,
    *,
    num_beams: int = 1081,
    lidar_backend: str = "caster",
    peer: str | None = None,
    repeats: int = 3,
    seed: int = 0,
    physics_only: bool = False,
    peer_lidar_range: float | None = None,
    peer_autoreset: bool = True,
    config_overrides: dict[str, Any] | None = None,
    progress: Emit | None = None,
) -> dict[str, Any]:
    """Measure the environment's throughput with random actions.

    Args:
      world: a registered world name, a world file, or a procgen name.
      num_agents: robots per world (``None``: the world's default).
      num_worlds: world instances stepped together (the vmap batch).
      steps: batched steps per timed scan.
      num_beams: lidar beams per robot.
      lidar_backend: ``"caster"`` or ``"mjx"``.
      peer: ``None`` or ``"jaxnav"`` (JaxMARL's JaxNav, measured the same way in the same call).
      repeats: steady-state runs; the median is reported.
      seed: PRNG seed of resets and actions.
      physics_only: also measure the same loop with the lidar cast replaced by a constant.
      peer_lidar_range: JaxNav's ``lidar_max_range`` (m); ``None`` keeps its default (6 m).
      peer_autoreset: time JaxMARL's public ``step``, which also computes a whole reset every
        step (as its training loops do); ``False`` times ``step_env`` alone (no episode ends).
      config_overrides: further dotted-key environment overrides.
      progress: a line per phase of every measurement (compile, timed runs), with an ETA.

    Returns:
      A JSON-serialisable dict: the setup, the versions and device, the timings and rates of
      mjnav at the top level, and ``physics_only`` / ``peer`` sub-dicts of the same timing keys
      (the peer's also has ``ratio`` = mjnav's agent-steps/s over the peer's).

    Raises:
      ConfigError: invalid sizes or an unknown peer.
      MjnavError: the peer's package is not installed, or the batch would not fit the device's
        free memory (estimated before anything is allocated; see :func:`check_memory`).
    """
    from mjnav.sim.env import make_env

    _check_bench_args(num_worlds, steps, repeats, peer)
    overrides = dict(config_overrides or {})
    overrides.update({"lidar.num_beams": int(num_beams), "lidar.backend": lidar_backend})
    env = make_env(world, num_agents, config_overrides=overrides)
    memory = check_memory(env, num_worlds)
    sizes = dict(num_worlds=int(num_worlds), num_agents=env.num_agents, steps=int(steps))
    result = _bench_setup(env, world, sizes, num_beams, lidar_backend, repeats, seed, memory)
    reset, step = _mjnav_fns(env)
    timed = dict(repeats=int(repeats), seed=int(seed), progress=progress, **sizes)
    result.update(_measure(reset, step, **timed))
    if physics_only:
        reset, step = _mjnav_fns(_physics_only_env(env))
        result["physics_only"] = _measure(reset, step, label="mjnav without lidar", **timed)
    if peer == "jaxnav":
        result["peer"] = _measure_jaxnav(env, timed, peer_lidar_range, peer_autoreset)
        result["peer"]["ratio"] = result["agent_steps_per_s"] / result["peer"]["agent_steps_per_s"]
    return result


def _check_bench_args(num_worlds: int, steps: int, repeats: int, peer: str | None) -> None:
    """Refuse non-positive sizes and an unknown or missing peer, before any measurement."""
    for name, value in (("num_worlds", num_worlds), ("steps", steps), ("repeats", repeats)):
        if int(value) < 1:
            raise ConfigError(name, f"must be positive, got {value}")
    if peer is not None and peer not in PEERS:
        raise ConfigError("peer", f"unknown {peer!r} (one of {PEERS})")
    if peer is not None:
        _import_jaxnav()  # fail before the long mjnav measurement


def _bench_setup(
    env: Any,
    world: str,
    sizes: dict[str, int],
    num_beams: int,
    lidar_backend: str,
    repeats: int,
    seed: int,
    memory: int,
) -> dict[str, Any]:
    """The setup part of a :func:`run_bench` result: what was measured, on what, with what."""
    return {
        "world": str(world),
        "world_name": env.world.name,
        **sizes,
        "num_beams": int(num_beams),
        "lidar_backend": lidar_backend,
        "repeats": int(repeats),
        "seed": int(seed),
        "observation_size": int(env.observation_size),
        "action_size": int(env.action_size),
        "memory_estimate_bytes": int(memory),
        **_environment(),
        "config": env.config.to_dict(),
    }


def _measure_jaxnav(
    env: Any, timed: dict[str, Any], lidar_range: float | None, autoreset: bool
) -> dict[str, Any]:
    """JaxMARL's JaxNav measured as mjnav was (same sizes, repeats and seed), with its setup."""
    _, jaxmarl_version = _import_jaxnav()
    with warnings.catch_warnings():
        # JaxNav's own harmless warnings: its default goal distance exceeds its map, and a
        # bool scatter of int values in its lidar.
        warnings.filterwarnings("ignore", message="max_dist_to_goal")
        warnings.filterwarnings("ignore", message="scatter inputs have incompatible types")
        peer_env, peer_cfg = _jaxnav_env(env, lidar_range)
        reset, step = _jaxnav_fns(peer_env, autoreset=autoreset)
        timing = _measure(reset, step, label="jaxnav", **timed)
    return {
        "name": "jaxnav",
        "package": "jaxmarl",
        "version": jaxmarl_version,
        "config": peer_cfg,
        "autoreset": bool(autoreset),
        **timing,
    }


def _timing_lines(label: str, r: dict[str, Any]) -> list[str]:
    return [
        f"{label}: {r['agent_steps_per_s']:,.0f} agent-steps/s, "
        f"{r['world_steps_per_s']:,.0f} world-steps/s, {r['ms_per_step']:.3f} ms/batched step",
        f"  compile {r['compile_s']:.2f} s, first call {r['first_call_s']:.3f} s, "
        f"reset {r['reset_s']:.2f} s, median of {len(r['times_s'])}: {r['time_s']:.4f} s",
    ]


def format_report(result: dict[str, Any]) -> str:
    """Human-readable lines for a :func:`run_bench` result, ending with it as one JSON line."""
    r = result
    lines = [
        f"device: {r['device_kind']} ({r['platform']}, {r['device_count']} device(s)); "
        f"jax {r['jax_version']}, mujoco {r['mujoco_version']}, python {r['python_version']}",
        f"world {r['world_name']!r}: {r['num_worlds']} worlds x {r['num_agents']} agents, "
        f"{r['num_beams']} beams ({r['lidar_backend']}), "
        f"{r['steps']} steps x {r['repeats']} repeats",
    ]
    lines += _timing_lines("mjnav", r)
    if "physics_only" in r:
        p = r["physics_only"]
        lines += _timing_lines("mjnav without lidar", p)
        lines.append(f"  lidar share of step time: {1.0 - p['time_s'] / r['time_s']:.0%}")
    if "peer" in r:
        p = r["peer"]
        c = p["config"]
        lines.append(
            f"peer {p['name']} ({p['package']} {p['version']}): {c['lidar_num_beams']} beams, "
            f"range {c['lidar_max_range']} m in {c['lidar_samples_per_beam']} samples, "
            f"map {c['map_id']} {c['map_size']}, "
            f"{'step with auto-reset' if p['autoreset'] else 'step_env (no auto-reset)'}"
        )
        lines += _timing_lines(p["name"], p)
        lines.append(f"mjnav / {p['name']} agent-steps/s: {p['ratio']:.2f}x")
    # Six significant digits: timings and rates mean no more, and config values such as
    # 19.999999999999996 (a product of floats) read as what they are.
    lines.append(json.dumps(stamp("mjnav.bench", rounded(result, significant=6))))
    return "\n".join(lines)


def run_train_bench(
    cfg: Any, updates: int = 10, seed: int = 0, progress: Emit | None = None, split: bool = False
) -> dict[str, Any]:
    """Training throughput with learning: agent-steps/s of the jitted PPO/A2C update of ``cfg``.

    Each start-up phase (worlds built, init, reset, compile + first update) is printed with its
    seconds as it ends, so a benchmark stopped early still says where it was. Then ``updates``
    further updates are timed one by one (each blocks on its metrics, as the training loop does).
    Nothing is written to disk. The agent-steps of an update are ``unroll_length x agents``; each
    update also runs ``num_updates_per_batch`` epochs of SGD over them, so this is the number a
    training run shows as ``perf/agent_steps_per_s``.

    ``split`` also times the update's two halves apart (median of ``min(updates, 3)`` calls each,
    after their own compilation): the rollout (environment steps and policy inference), the same
    unroll with the environment alone (zero actions, no network), and the learning (normaliser and
    SGD epochs), so the profile says where an update's time goes.
    """
    from mjnav.learn.increment import PhaseClock
    from mjnav.learn.ppo import make_trainer, reset_over_devices, shard_over_devices

    if updates < 1:
        raise ConfigError("updates", f"must be >= 1, got {updates}")
    clock = PhaseClock(progress or (lambda _: None), prefix="bench-train ")
    env, _, _, init, update = make_trainer(cfg)
    clock.mark("worlds built", f"{len(env.slots)} worlds, {env.num_envs} agents")
    t0 = time.perf_counter()
    state = init(jax.random.PRNGKey(seed))
    jax.block_until_ready(state)
    clock.mark("weights initialised")
    env_state = reset_over_devices(
        env, jax.random.split(jax.random.PRNGKey(seed + 1), env.num_envs)
    )
    state, env_state, n_dev = shard_over_devices(state, env_state, env)
    jax.block_until_ready(env_state)
    clock.mark("worlds reset")
    reset_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, env_state, metrics = update(state, env_state)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - t0
    clock.mark("compile + first update")
    bar = Progress(updates, "timed updates", "bench-train", progress)
    times = []
    for i in range(updates):
        t0 = time.perf_counter()
        state, env_state, metrics = update(state, env_state)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - t0)
        bar.update(i + 1)
    per_update = cfg.unroll_length * env.num_envs
    median = statistics.median(times)
    result = {
        "kind": "train",
        **update_settings(cfg, env),
        "devices_used": int(n_dev),
        "agent_steps_per_update": int(per_update),
        "reset_s": reset_s,
        "compile_s": compile_s,
        "times_s": times,
        "time_s": median,
        "agent_steps_per_s": per_update / median,
        "goal_rate_last": float(metrics["episode/goal_rate"]),
        "phases_s": clock.phases,
    }
    if split:
        result["split_s"] = _time_halves(cfg, env, update, state, env_state, min(updates, 3), clock)
    return {**result, **_environment()}


def update_settings(cfg: Any, env: Any) -> dict[str, Any]:
    """The settings that shape an update, as ``bench-train`` (and ``--cost``) report them."""
    return {
        "algo": cfg.algo,
        "worlds": list(cfg.worlds),
        "agents": int(env.num_envs),
        "num_beams": int(cfg.num_beams),
        "unroll_length": int(cfg.unroll_length),
        "minibatch_size": int(cfg.minibatch_size),
        "num_updates_per_batch": int(cfg.num_updates_per_batch),
        "compute_dtype": cfg.compute_dtype,
    }


def _time_halves(
    cfg: Any, env: Any, update: Any, state: Any, env_state: Any, repeats: int, clock: Any
) -> dict[str, float]:
    """Median seconds of an update's rollout, of the same unroll with the environment alone, and of
    its learning half (see :func:`run_train_bench`)."""
    from mjnav.learn.ppo import update_parts

    collect, learn = update_parts(update)
    zeros = jnp.zeros((env.num_envs, env.action_size))

    def env_only(env_state: Any) -> Any:
        def step(s: Any, _: Any) -> tuple[Any, None]:
            return env.step(s, zeros), None

        return jax.lax.scan(step, env_state, None, length=cfg.unroll_length)[0]

    env_only_j = jax.jit(env_only)

    def timed(fn: Callable[[], Any]) -> float:
        jax.block_until_ready(fn())  # compiles
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    keys, _, data = collect(state, env_state)
    out = {
        "rollout": timed(lambda: collect(state, env_state)[2].reward),
        "env_only_unroll": timed(lambda: env_only_j(env_state).obs),
        "learn": timed(lambda: learn(state, keys, data)[1]),
    }
    out["policy_inference"] = max(out["rollout"] - out["env_only_unroll"], 0.0)
    n_mb, epochs = _minibatches(cfg, env.num_envs)
    out["per_minibatch_step"] = out["learn"] / (n_mb * epochs)
    clock.mark("halves timed", ", ".join(f"{k} {v:.3f} s" for k, v in out.items()))
    return out


def _minibatches(cfg: Any, num_envs: int) -> tuple[int, int]:
    """(minibatches per epoch, epochs) of an update."""
    from mjnav.learn.config import ppo_kwargs

    kw = ppo_kwargs(cfg, num_envs)
    return kw["num_minibatches"], kw["num_updates_per_batch"]


def format_train_report(r: dict[str, Any]) -> str:
    """Human-readable lines for a :func:`run_train_bench` result, ending with it as one JSON line."""
    lines = [
        f"device: {r['device_kind']} ({r['platform']}, {r['devices_used']} of "
        f"{r['device_count']} device(s)); jax {r['jax_version']}, mujoco {r['mujoco_version']}, "
        f"brax {r['brax_version']}, python {r['python_version']}",
        f"{r['algo']} on {', '.join(r['worlds'])}: {r['agents']} agents, {r['num_beams']} beams, "
        f"unroll {r['unroll_length']}, minibatch {r['minibatch_size']}, "
        f"{r['num_updates_per_batch']} epochs, {r['compute_dtype']}",
        f"training: {r['agent_steps_per_s']:,.0f} agent-steps/s with learning "
        f"({r['time_s']:.3f} s per update of {r['agent_steps_per_update']:,} agent-steps, "
        f"median of {len(r['times_s'])})",
        f"  compile + first update {r['compile_s']:.1f} s, init + reset {r['reset_s']:.1f} s",
    ]
    if "split_s" in r:
        sp = r["split_s"]
        lines.append(
            f"  per update: rollout {sp['rollout']:.3f} s (environment alone "
            f"{sp['env_only_unroll']:.3f} s, policy inference {sp['policy_inference']:.3f} s), "
            f"learning {sp['learn']:.3f} s ({sp['per_minibatch_step'] * 1e3:.2f} ms per minibatch step)"
        )
    # No float noise (compile_s), and the schema of docs/json.md.
    lines.append(json.dumps(stamp("mjnav.bench-train", rounded(r, significant=6))))
    return "\n".join(lines)


__all__ = [
    "PEERS",
    "PEER_INSTALL",
    "check_memory",
    "format_report",
    "format_train_report",
    "free_memory",
    "run_bench",
    "run_train_bench",
    "state_bytes",
    "update_settings",
]
