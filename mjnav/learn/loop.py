"""The training loops: PPO/A2C (resumable, Orbax checkpoints, best-by-success, TensorBoard) and DDQN.

:func:`train` owns the outer loop around :mod:`mjnav.learn.ppo`'s compiled update: it validates the
configuration and builds the worlds before writing anything, resumes from the newest intact checkpoint
(a damaged one is set aside), logs one curve record per update, keeps the best windowed training
success as its own checkpoint, and stops on the budget, the paper's success criterion or a time limit
with a checkpoint either way. The environment state is not saved: a resumed run resets its worlds with
a key from the saved RNG. Every file goes through :mod:`mjnav.learn.runs`.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import os
import shlex
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mjnav.errors import ConfigError, MjnavError
from mjnav.learn import increment, runs
from mjnav.learn.config import TrainConfig, check_resume
from mjnav.learn.networks import default_network_spec
from mjnav.learn.ppo import TrainState, make_trainer, reset_over_devices, shard_over_devices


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
        """The mean over worlds of the windowed success rates."""
        r = self.rates()
        return float(np.mean(list(r.values()))) if r else 0.0

    def reached(self, target: float) -> bool:
        """Whether the mean over worlds has reached ``target``."""
        return self.mean() >= target

    def metrics(self) -> dict[str, float]:
        """``world/<label>/goal_rate`` (windowed) and ``success/mean_over_worlds``."""
        m = {f"world/{k}/goal_rate": v for k, v in self.rates().items()}
        m["success/mean_over_worlds"] = self.mean()
        return m


def start_from_policy(state: TrainState, spec: dict[str, Any], source: str | Path) -> TrainState:
    """``state`` with the normaliser and policy (and value, if saved) of the run or policy ``source``.

    The optimizer state is kept as initialised (Adam's moments are zero whatever the weights).
    Leaves are cast to the dtypes of ``state`` so the jitted update does not recompile.

    Raises:
      ConfigError: ``source``'s network differs from ``spec`` (beams, frames, action space, ...).
      MjnavError: ``source`` is not a readable run or policy directory.
    """
    return _start_from(state, spec, source)[0]


def _start_from(
    state: TrainState, spec: dict[str, Any], source: str | Path
) -> tuple[TrainState, bool]:
    """:func:`start_from_policy`, and whether ``source`` held a value network (read once, with
    the weights: a shipped policy holds none)."""
    # The networks are compared before any weights are read: a policy of another beam count,
    # frame count or head is named as such, not reported as unreadable weights.
    source_spec = check_init_from(source)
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
    _, _, loaded = runs.load_run(source)

    def like(ref: Any, new: Any) -> Any:
        fit = lambda r, x: increment.like_array(r, np.asarray(x).reshape(r.shape))  # noqa: E731
        return jax.tree.map(fit, ref, new)

    try:
        params = state.params.replace(policy=like(state.params.policy, loaded[1]))
        if len(loaded) > 2:
            params = params.replace(value=like(state.params.value, loaded[2]))
        normalizer = like(state.normalizer_params, loaded[0])
    except (ValueError, TypeError) as e:  # same spec keys, other shapes (a hand-edited folder)
        raise ConfigError("init_from", f"{source}: weights do not fit this network: {e}") from None
    return state.replace(params=params, normalizer_params=normalizer), len(loaded) > 2


def check_init_from(source: str | Path) -> dict[str, Any]:
    """``--init-from``'s folder checked without reading weights or building anything: a run or
    policy folder (in :func:`runs.policy_dir_problem`'s words) of a PPO/A2C policy. Returns its
    network spec.

    Raises:
      MjnavError: not a run or policy folder; ConfigError: a DDQN Q-network.
    """
    runs.check_policy_dir(source)
    spec = runs.load_spec(source)
    if runs.is_ddqn_spec(spec):
        raise ConfigError("init_from", f"{source}: a DDQN Q-network, not a PPO/A2C policy")
    return spec


def _prepare_out(cfg: TrainConfig, resume: bool, log: Callable[[str], None]) -> TrainConfig:
    """Check ``cfg.out`` before any work: a fresh run refuses a folder with a run that has learned
    something and takes over one a failed start left behind; a resume needs the run and refuses
    changed settings. Returns the config to run (with the saved provenance of ``init_from``)."""
    out = runs.check_output_dir(cfg.out)
    if cfg.init_from and not resume:  # before any world is built (a resume ignores it)
        check_init_from(cfg.init_from)
    if resume:
        if not (out / "config.json").is_file():
            raise ConfigError("out", f"{out} holds no run to resume")
        saved = runs.load_config(out)
        check_resume(saved, cfg, f"{out}/config.json")
        if saved.num_timesteps != cfg.num_timesteps:
            log(f"budget: {saved.num_timesteps:,} -> {cfg.num_timesteps:,} agent-steps")
        if cfg.init_from is None and saved.init_from:
            # Keep the first session's provenance in the config.json rewritten below.
            cfg = dataclasses.replace(cfg, init_from=saved.init_from)
    elif (out / "config.json").is_file():
        if not runs.is_half_made(out):
            raise ConfigError("out", f"{out} already holds a run; pass --resume to continue it")
        removed = runs.clear_half_made(out)
        log(f"{out}: replacing a run that never reached a checkpoint ({' '.join(removed)})")
    return cfg


def _header(cfg: TrainConfig, env: Any) -> str:
    return (
        f"training {cfg.algo} preset {cfg.preset} on {', '.join(cfg.worlds)} ({env.num_envs} agents) "
        f"for {cfg.num_timesteps:,} agent-steps ({jax.default_backend()}) -> {cfg.out}"
    )


FAULT_ENV = "MJNAV_FAULT_AT"


def fault_point(point: str, update: int) -> None:
    """Tests' fault injection: SIGKILL this process at ``point`` when ``$MJNAV_FAULT_AT`` names it
    (``compile``, ``between:K`` after update K's curve line, ``checkpoint:K`` while checkpoint K is
    written); ``sigint:K`` sends SIGINT after update K's curve line and again during the save it
    causes (Ctrl-C twice). ``compile`` kills from a timer 1 s into the session's first update, the
    compilation. Without the variable (every real run) this does nothing."""
    want = os.environ.get(FAULT_ENV)
    if not want:
        return
    name, _, at = want.partition(":")
    if at and int(at) != update:
        return
    if name == "sigint" and point in ("between", "checkpoint"):
        os.kill(os.getpid(), signal.SIGINT)
        return
    if name != point:
        return
    if point == "compile":
        timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGKILL))
        timer.daemon = True
        timer.start()
    else:
        os.kill(os.getpid(), signal.SIGKILL)


class TrainingInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped :func:`train`, after what it had saved (said in the message):
    ``signum``, the ``update`` and ``agent_steps`` saved (None where the session saved nothing)."""

    def __init__(self, message: str, signum: int, update: int | None, agent_steps: int | None):
        super().__init__(message)
        self.signum, self.update, self.agent_steps = signum, update, agent_steps

    @property
    def exit_code(self) -> int:
        """The shell's code of a process ended by the signal: 130 (SIGINT), 143 (SIGTERM)."""
        return 128 + self.signum


class StopSignals:
    """SIGINT and SIGTERM while training: the first is noted and the loop stops after the update in
    progress with a checkpoint; one that comes while it saves is said and otherwise ignored, so a
    second Ctrl-C cannot cut the save short (SIGKILL still can; the save is atomic either way).

    A context manager; outside the main thread (where Python cannot take signals) it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def name(self) -> str:
        """``SIGINT`` or ``SIGTERM`` (of the first signal received)."""
        return signal.Signals(self.received).name if self.received is not None else ""

    def _handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.received is None:
            self.received = signum
            self.log(f"\n{name}: stopping after the update in progress, with a checkpoint")
        else:
            self.log(
                f"{name}: already stopping (the update in progress, then a checkpoint); wait, "
                "or kill -9 to stop without the checkpoint"
            )

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


def _resume_command(out: Path, state_dir: Any, compile_cache: Any) -> str:
    """The command line that continues the run in ``out`` (with its state and cache folders)."""
    cmd = ["mjnav", "train", "--out", str(out), "--resume"]
    if state_dir is not None:
        cmd += ["--state", str(state_dir)]
    if compile_cache is not None:
        cmd += ["--compile-cache", str(compile_cache)]
    return shlex.join(cmd)


def _interrupted(
    signals: StopSignals, out: Path, records: list[dict[str, Any]], resumed: int | None, cmd: str
) -> TrainingInterrupted:
    """The one line an interrupted run ends with: what was saved and the command that resumes."""
    assert signals.received is not None
    if records:
        last = records[-1]
        update, steps = int(last["update"]), int(last["agent_steps"])
        saved = f"{out}/checkpoints/{update} and {out}/params.msgpack"
        text = f"saved update {update} ({steps:,} agent-steps): {saved}; resume with: {cmd}"
    elif resumed is not None:
        update, steps = None, None
        text = f"nothing new since checkpoint {resumed} of {out}; resume with: {cmd}"
    else:
        update, steps = None, None
        text = "before the first update: nothing trained, nothing kept; start it again"
    return TrainingInterrupted(f"{signals.name}: {text}", signals.received, update, steps)


def train(
    cfg: TrainConfig,
    *,
    resume: bool = False,
    checkpoint_every: int = 10,
    time_limit_s: float | None = None,
    log: Callable[[str], None] = print,
    progress_bar: bool = True,
    state_dir: str | Path | None = None,
    compile_cache: str | Path | None = None,
    clock: increment.PhaseClock | None = None,
) -> tuple[TrainState, dict[str, Any], list[dict[str, float]]]:
    """Run (or resume) PPO/A2C for ``cfg.num_timesteps`` agent-steps; returns (state, spec, curve).

    Stops early once ``cfg.success_target`` is met (see :class:`SuccessTracker`) or after
    ``time_limit_s`` seconds of training counted from the end of the first update, so the
    compilation does not eat the budget (a checkpoint is written either way, so ``resume``
    continues a time-limited run).

    ``state_dir`` keeps the run's compact state (:mod:`mjnav.learn.increment`) there, rewritten at
    every checkpoint; a resume takes the newer of it and the newest intact checkpoint, so a run
    whose ``checkpoints/`` is gone (a fresh device machine) continues from it. ``compile_cache``
    is the folder of JAX's persistent compilation cache, packed into ``state_dir`` after the first
    update. ``clock`` logs each start-up phase with its seconds.

    SIGINT (Ctrl-C) or SIGTERM stops the run after the update in progress with a checkpoint and
    ``params.msgpack``, as a time limit does, then raises :class:`TrainingInterrupted`, whose
    message names the update and agent-steps saved and the command that resumes; a second signal
    during the save is ignored.

    Nothing is written until the worlds are built, the program is compiled and the starting weights
    (``init_from`` or the checkpoint) are loaded; a run that fails before its first checkpoint
    removes what it wrote, so the corrected retry is not blocked. Writes into ``cfg.out``:
    ``config.json``, ``network.json``, ``checkpoints/`` (Orbax, the last 3), ``best/`` and
    ``best.json`` (the best ``success/mean_over_worlds`` so far), ``progress.jsonl`` (one line per
    update, appended), ``devices.jsonl``, ``tb/`` (TensorBoard scalars) and the final
    ``params.msgpack`` (the brax ``(normalizer, policy, value)`` tuple, as :func:`runs.save_run`).
    """
    import orbax.checkpoint as ocp
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    if cfg.algo == "ddqn":
        raise ConfigError("algo", "ddqn is trained by train_ddqn, not the PPO loop")
    clock = clock or increment.PhaseClock(log)
    cfg = _prepare_out(cfg, resume, log)
    out = Path(cfg.out)
    env, spec, _, init, update = make_trainer(cfg)  # builds every world: bad names fail here
    clock.mark("worlds built", f"{len(env.slots)} worlds, {env.num_envs} agents")
    log(_header(cfg, env))
    state, resumed_step = _starting_state(cfg, out, init, spec, resume, state_dir, clock, log)
    resume_cmd = _resume_command(out, state_dir, compile_cache)
    inc = _Increment(state_dir, compile_cache, increment.config_digest(cfg), clock, log)
    with StopSignals(log) as signals:  # SIGINT/SIGTERM: a checkpoint, then TrainingInterrupted
        try:
            runs.write_run_header(out, cfg, spec)
            manager = runs.checkpoint_manager(out / "checkpoints")
            best_manager = runs.checkpoint_manager(out / "best", max_to_keep=1)
            state, records, stop_reason, _ = _run_updates(
                cfg,
                out,
                env,
                update,
                state,
                manager,
                best_manager,
                checkpoint_every,
                time_limit_s,
                log,
                progress_bar,
                ocp,
                SummaryWriter,
                tqdm,
                inc,
                signals,
                resumed_step=resumed_step,
                warm=resumed_step is not None or bool(cfg.init_from),
            )
            if signals.received is not None and not records:  # stopped before any update
                raise _interrupted(signals, out, records, resumed_step, resume_cmd)
        except BaseException:
            # A start that never reached a checkpoint leaves nothing that could block the retry.
            if resumed_step is None and not runs.has_checkpoint(out):
                runs.clear_half_made(out)
            raise
        log(f"stopped after {int(state.env_steps):,} agent-steps: {stop_reason}")
        params = (state.normalizer_params, state.params.policy, state.params.value)
        runs.save_run(out, cfg, params, spec, None, env)
    if signals.received is not None:
        raise _interrupted(signals, out, records, resumed_step, resume_cmd)
    return state, spec, records


def _starting_state(
    cfg: TrainConfig,
    out: Path,
    init: Callable[[jax.Array], TrainState],
    spec: dict[str, Any],
    resume: bool,
    state_dir: str | Path | None,
    clock: increment.PhaseClock,
    log: Callable[[str], None],
) -> tuple[TrainState, int | None]:
    """The state the session starts from, and the update it resumes (None: a fresh run): fresh
    weights, those of ``init_from``, or the run's newest checkpoint (its curve cut back to it)."""
    state = init(jax.random.PRNGKey(cfg.seed))
    jax.block_until_ready(state)
    clock.mark("weights initialised")
    resumed_step = None
    if resume:
        state, resumed_step = _restore(cfg, out, state, state_dir, log)
    if resumed_step is not None:
        log(f"resumed from update {resumed_step} at {int(state.env_steps):,} agent-steps")
        runs.truncate_curve(out / "progress.jsonl", resumed_step)
        _drop_stale_best(out, resumed_step, log)
    elif cfg.init_from:
        state, with_value = _start_from(state, spec, cfg.init_from)
        if with_value:
            log(f"policy, value and normaliser start from {cfg.init_from}")
        else:
            # Measured (docs/results.md): fine-tuning the shipped policy with a fresh critic lost
            # success in most worlds even at a learning rate of 3e-5.
            log(
                f"policy and normaliser start from {cfg.init_from}; it holds no value network (a "
                "shipped policy), so the critic starts untrained and its first advantages are "
                "noise that degrades the policy: fine-tune from the training run's folder "
                "(params.msgpack holds the value) where you have it"
            )
    return state, resumed_step


def _restore(
    cfg: TrainConfig,
    out: Path,
    target: TrainState,
    state_dir: str | Path | None,
    log: Callable[[str], None],
) -> tuple[TrainState, int]:
    """The newest of the run's intact checkpoint and its compact state (``state_dir``).

    Raises:
      ConfigError: there is neither (a resume from nothing would silently start from fresh
        weights and append a second curve; the message says what to do instead).
    """
    state, step = runs.restore_latest_intact(out, target, log)
    if increment.has_compact_state(state_dir):
        meta = increment.read_compact_meta(state_dir)
        if step is None or meta["update"] > step:
            state, step = increment.load_compact_state(
                state_dir, target, increment.config_digest(cfg), meta
            )
            log(f"compact state of update {step} read from {state_dir}")
    if step is None and (out / "best").is_dir():
        manager = runs.checkpoint_manager(out / "best", max_to_keep=1)
        steps = manager.all_steps()
        if runs.read_best(out) is not None and steps:
            import orbax.checkpoint as ocp

            step = max(steps)
            state = manager.restore(step, args=ocp.args.StandardRestore(target))
            log(f"{out}/checkpoints: none left; resuming from the best checkpoint (update {step})")
    if step is None:
        raise ConfigError(
            "out",
            f"{out}: holds no checkpoint, best checkpoint or compact state to resume; "
            "start a new --out (with --init-from to keep its policy)",
        )
    # Orbax returns the normaliser's std_eps strongly typed; with the fresh state's weak type the
    # compiled update (in this process, or in the compile cache) is used instead of compiled again.
    return jax.tree.map(increment.like_array, target, state), step


def _drop_stale_best(out: Path, step: int, log: Callable[[str], None]) -> None:
    """After resuming from update ``step``, a best checkpoint of a later update belongs to the
    discarded timeline: it is removed with its best.json, so the next update sets a new best."""
    best = runs.read_best(out)
    if best is None or int(best["update"]) <= step:
        return
    manager = runs.checkpoint_manager(out / "best", max_to_keep=1)
    for stale in manager.all_steps():
        if stale > step:
            manager.delete(stale)
    (out / "best.json").unlink(missing_ok=True)
    log(
        f"{out}/best.json: its update {best['update']} is past the resumed update {step}; "
        "removed (a new best is kept from the next update)"
    )


@dataclasses.dataclass
class _Increment:
    """What the update loop does for increments: compact state at checkpoints, the compile cache
    packed once after the first update, phase times."""

    state_dir: str | Path | None
    compile_cache: str | Path | None
    digest: str
    clock: increment.PhaseClock
    log: Callable[[str], None]

    def checkpoint(self, out: Path, state: TrainState, update: int) -> None:
        if self.state_dir is not None:
            increment.save_compact_state(self.state_dir, out, state, update, self.digest)

    def first_update_done(self) -> None:
        if self.state_dir is None or self.compile_cache is None:
            return
        dest = Path(self.state_dir) / increment.cache_archive_name()
        n = increment.count_cache_entries(self.compile_cache)
        try:
            increment.pack_compile_cache(
                self.compile_cache, dest, limit=increment.RETURN_LIMITS["file_bytes"]
            )
            mib = dest.stat().st_size / 2**20
            self.clock.mark("compile cache packed", f"{n} entries, {mib:.1f} MiB -> {dest}")
        except MjnavError as e:  # too large to come back: training goes on without it
            self.log(f"compile cache not kept: {e}")


def _reset_and_shard(
    out: Path, env: Any, state: TrainState, done_updates: int, inc: _Increment, log: Any
) -> tuple[TrainState, Any]:
    """Reset the worlds with a key of the (restored) RNG, spread the batch over the devices and
    record this session's split in ``devices.jsonl`` (a resumed run may use another count)."""
    rng_env = jax.random.fold_in(state.rng, 7)
    # Each device (and process) resets only the worlds it will step.
    env_state = reset_over_devices(env, jax.random.split(rng_env, env.num_envs))
    jax.block_until_ready(env_state)
    inc.clock.mark("worlds reset", f"{env.num_envs} agents")
    state, env_state, n_dev = shard_over_devices(state, env_state, env)
    if n_dev > 1:
        log(f"data-parallel over {n_dev} devices: {env.num_envs // n_dev} agents each")
    with (out / "devices.jsonl").open("a") as f:
        split = {s.label: s.num_worlds // n_dev for s in env.slots}
        rec = {"devices": n_dev, "platform": jax.default_backend(), "from_update": done_updates}
        f.write(
            json.dumps({**rec, "agents_per_device": env.num_envs // n_dev, "worlds": split}) + "\n"
        )
    return state, env_state


def _budget_updates(cfg: TrainConfig, per_update: int, log: Callable[[str], None]) -> int:
    """The updates that reach the budget: whole updates, so a budget that is not a multiple of
    one update is rounded up, and said so in the option's own name."""
    total = max(1, -(-cfg.num_timesteps // per_update))
    if total * per_update != cfg.num_timesteps:
        log(
            f"--timesteps {cfg.num_timesteps:,} rounded up to {total:,} whole "
            f"{'update' if total == 1 else 'updates'} of "
            f"{per_update:,} agent-steps: {total * per_update:,} agent-steps"
        )
    return total


def _carry_over(out: Path, done_updates: int, tracker: SuccessTracker) -> tuple[float, float]:
    """What a resumed run carries over from its curve: the wall clock and the criterion's window
    (fed into ``tracker``); returns ``(wall seconds before, best success so far)``. A fresh run:
    ``(0, -1)``, so its first update is the best so far by definition and ``best/`` exists."""
    if not done_updates:
        return 0.0, -1.0
    wall_before = 0.0
    for rec in runs.read_curve(out / "progress.jsonl"):
        wall_before = rec.get("time/wall_s", wall_before)
        tracker.add(rec)
    best = runs.read_best(out)
    return wall_before, best["success"] if best else -1.0


@dataclasses.dataclass
class _Timing:
    """The loop's clocks: the rate of each update, the curve's wall clock (carried over a resume)
    and the time limit, which counts from the end of the session's first (compiling) update."""

    per_update: int
    first: int
    wall_before: float
    inc: _Increment
    t_start: float = dataclasses.field(default_factory=time.time)
    t_last: float = 0.0
    t_trained: float | None = None

    def after_update(self, u: int) -> dict[str, float]:
        """Mark update ``u`` (0-based) done; returns its ``perf/`` and ``time/`` metrics."""
        now = time.time()
        if self.t_trained is None:
            self.inc.clock.mark("first update (compile + run)", f"{self.per_update:,} agent-steps")
            self.inc.first_update_done()
            self.t_trained = time.time()
        elif u == self.first + 1:
            self.inc.clock.mark("second update (run only)")
        rate = self.per_update / max(now - (self.t_last or self.t_start), 1e-9)
        self.t_last = now
        return {
            "perf/agent_steps_per_s": rate,
            "time/wall_s": self.wall_before + now - self.t_start,
        }

    def trained_s(self) -> float:
        """Seconds of training since the end of the first update."""
        return time.time() - (self.t_trained or time.time())


def _save_best(
    out: Path, best_manager: Any, ocp: Any, state: TrainState, update: int, success: float
) -> None:
    """Keep ``state`` as the best checkpoint (it survives a later decay: Orbax keeps the last 3)."""
    for stale in best_manager.all_steps():
        # A best saved after the checkpoint a resume started from was worse than this one (else
        # success would not exceed it); Orbax keeps the highest step.
        if stale >= update:
            best_manager.delete(stale)
    best_manager.save(update, args=ocp.args.StandardSave(state), force=True)
    best_manager.wait_until_finished()
    runs.write_best(
        out, {"update": update, "agent_steps": int(state.env_steps), "success": success}
    )


def _stop_reason(
    cfg: TrainConfig,
    tracker: SuccessTracker,
    timing: _Timing,
    time_limit_s: float | None,
    signals: StopSignals | None,
    update: int,
) -> str | None:
    """Why the loop stops after this update (None: it goes on to the budget), agreed by every
    process (:func:`_agreed_stop`)."""
    reason = None
    if signals is not None and signals.received is not None:
        reason = f"interrupted by {signals.name}"
    elif cfg.success_target is not None and tracker.reached(cfg.success_target):
        reason = f"success target {cfg.success_target} reached"
    elif time_limit_s is not None and timing.trained_s() >= time_limit_s:
        reason = f"time limit of {time_limit_s:.0f} s of training reached"
    return _agreed_stop(str(update), reason, signals)


def _agreed_stop(key: str, reason: str | None, signals: StopSignals | None) -> str | None:
    """``reason`` to stop, made one for all processes (a signal or a time limit reaches one of
    them): all stop after the same update. Another process's signal counts as this one's, so every
    process ends as an interrupted run does (the checkpoint, the line, the exit status)."""
    from mjnav.learn import distributed

    own = None if signals is None else signals.received
    agreed, signum = distributed.agree_stop(key, reason, own)
    if signals is not None and signals.received is None and signum is not None:
        signals.received = signum
    return agreed


def _checkpoint(
    out: Path, manager: Any, ocp: Any, state: TrainState, update: int, inc: _Increment
) -> None:
    """Save ``state`` as checkpoint ``update`` (and the compact state), complete when it returns."""
    manager.save(update, args=ocp.args.StandardSave(state))
    fault_point("checkpoint", update)  # tests: a kill while the checkpoint is being written
    manager.wait_until_finished()
    inc.checkpoint(out, state, update)


class _Outputs:
    """Where each update's record goes: a line of ``progress.jsonl`` (flushed, so a kill loses at
    most the update in progress), TensorBoard scalars and the agent-step bar."""

    def __init__(
        self, out: Path, summary_writer: Any, tqdm: Any, total: int, per_update: int, show: bool
    ) -> None:
        self.writer = summary_writer(str(out / "tb"))
        self.curve = (out / "progress.jsonl").open("a")
        self.tqdm, self.total, self.per_update, self.show = tqdm, total, per_update, show
        self.bar: Any = None

    def add(self, rec: dict[str, float]) -> None:
        """Write one update's record (``update``, ``agent_steps`` and its metrics)."""
        self.curve.write(json.dumps(rec) + "\n")
        self.curve.flush()
        steps = int(rec["agent_steps"])
        for k, v in rec.items():
            if k not in ("update", "agent_steps"):
                self.writer.add_scalar(k, v, steps)
        if self.bar is None:  # made after the first update: its rate and ETA omit the compilation
            self.bar = self.tqdm(
                total=self.total * self.per_update,
                initial=int(rec["update"]) * self.per_update,
                unit="agent-step",
                unit_scale=True,
                disable=not self.show,
                dynamic_ncols=True,
            )
        else:
            self.bar.update(self.per_update)
        self.bar.set_postfix(
            success=f"{rec['episode/goal_rate']:.3f}",
            worlds=f"{rec['success/mean_over_worlds']:.3f}",
        )

    def close(self) -> None:
        """Close the bar, the TensorBoard writer and the curve file."""
        if self.bar is not None:
            self.bar.close()
        self.writer.close()
        self.curve.close()


def _run_updates(
    cfg: TrainConfig,
    out: Path,
    env: Any,
    update: Callable[..., Any],
    state: TrainState,
    manager: Any,
    best_manager: Any,
    checkpoint_every: int,
    time_limit_s: float | None,
    log: Callable[[str], None],
    progress_bar: bool,
    ocp: Any,
    summary_writer: Any,
    tqdm: Any,
    inc: _Increment,
    signals: StopSignals | None = None,
    resumed_step: int | None = None,
    warm: bool = False,
) -> tuple[TrainState, list[dict[str, float]], str, bool]:
    """The update loop of :func:`train`: (state, new curve records, stop reason, checkpointed)."""
    per_update = cfg.unroll_length * env.num_envs
    done_updates = int(state.env_steps) // per_update if resumed_step is None else resumed_step
    state, env_state = _reset_and_shard(out, env, state, done_updates, inc, log)
    total_updates = _budget_updates(cfg, per_update, log)
    if resumed_step is not None:  # the batch may have changed (another mix): what is left of it
        left = max(0, cfg.num_timesteps - int(state.env_steps))
        total_updates = done_updates + -(-left // per_update)
    tracker = SuccessTracker([s.label for s in env.slots], cfg.success_window)
    wall_before, best_success = _carry_over(out, done_updates, tracker)
    mixer = _Mixer(cfg, env, state, out if done_updates else None, log)
    env_state = mixer.start(env_state)
    if warm:
        env_state = _warm_up(cfg, update, state, env_state, inc)
    timing = _Timing(per_update, done_updates, wall_before, inc)
    outputs = _Outputs(out, summary_writer, tqdm, total_updates, per_update, progress_bar)
    records: list[dict[str, float]] = []
    stop_reason, saved_any = "--timesteps budget reached", False
    try:
        for u in range(done_updates, total_updates):
            if u == done_updates:
                early = signals is not None and signals.received is not None
                why = _agreed_stop(
                    f"start{u}", f"interrupted by {signals.name}" if early else None, signals
                )
                if why:
                    stop_reason = why  # before any update: no save
                    break
                fault_point("compile", u + 1)  # tests: a kill inside the first (compiling) update
            state, env_state, metrics = update(state, env_state)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            metrics.update(timing.after_update(u))
            tracker.add(metrics)
            metrics.update(tracker.metrics())
            env_state = mixer.after_update(env_state, tracker, u)
            records.append({"update": u + 1, "agent_steps": int(state.env_steps), **metrics})
            outputs.add(records[-1])
            fault_point("between", u + 1)  # tests: a kill after the curve line, before any save
            if metrics["success/mean_over_worlds"] > best_success:
                best_success = metrics["success/mean_over_worlds"]
                _save_best(out, best_manager, ocp, state, u + 1, best_success)
            stop = _stop_reason(cfg, tracker, timing, time_limit_s, signals, u + 1)
            if stop or (u + 1) % checkpoint_every == 0 or u + 1 == total_updates:
                _checkpoint(out, manager, ocp, state, u + 1, inc)
                saved_any = True
            if stop:
                stop_reason = stop
                break
    finally:
        outputs.close()
    return state, records, stop_reason, saved_any


def _warm_up(cfg: TrainConfig, update: Any, state: TrainState, env_state: Any, inc: _Increment):
    """Step the worlds ``cfg.warmup_steps`` (default ``max_steps``) with the starting policy
    before the first update of a run from trained weights, learning and counting nothing.

    A reset starts every robot at once; a trained policy then meets the others head-on together,
    and the first updates see only the episodes that end early (collisions), which knocked a
    resumed run's success to 0 for several updates. After the warm-up the episodes are spread over
    their phases as in the run that was stopped.
    """
    from mjnav.learn.ppo import update_warmup

    steps = cfg.max_steps if cfg.warmup_steps is None else cfg.warmup_steps
    if steps <= 0:
        return env_state
    key = jax.random.fold_in(state.rng, 11)
    env_state = update_warmup(update)(state, env_state, key, steps)
    jax.block_until_ready(env_state)
    inc.clock.mark("worlds warmed up", f"{steps} steps with the starting policy, not learned from")
    return env_state


class _Mixer:
    """The adaptive world mix inside the loop (``--world-mix adaptive``; nothing for ``fixed``):
    the assignment a resumed run had, then the next one after every update."""

    def __init__(
        self, cfg: TrainConfig, env: Any, state: TrainState, resumed: Path | None, log: Any
    ) -> None:
        self.on = getattr(env, "mix", "fixed") == "adaptive"
        self.env, self.state, self.resumed, self.log = env, state, resumed, log
        if self.on:
            from mjnav.learn.mix import WorldMix

            self.mix = WorldMix(env, cfg.mix_floor, cfg.mix_rate)
            self.reassign = jax.jit(env.reassign)

    def start(self, env_state: Any) -> Any:
        """A resumed run continues with the instances per world of its last curve line."""
        if not self.on or self.resumed is None:
            return env_state
        recs = runs.read_curve(self.resumed / "progress.jsonl")
        last = recs[-1] if recs else {}
        counts = {
            k.split("/")[1]: v
            for k, v in last.items()
            if k.startswith("world/") and k.endswith("/instances")
        }
        assign = self.mix.from_counts(counts)
        if assign is None:
            self.log(
                "world mix: the run's last line has no instances of these worlds; starting from the fixed mix"
            )
            return env_state
        key = jax.random.fold_in(self.state.rng, 13)
        return self.reassign(env_state, assign, key)

    def after_update(self, env_state: Any, tracker: SuccessTracker, u: int) -> Any:
        """Move instances towards the targets of the windowed success rates."""
        if not self.on:
            return env_state
        now = self.env.assignment(env_state)
        nxt = self.mix.step(now, tracker.rates())
        if all(np.array_equal(a, b) for a, b in zip(now, nxt, strict=True)):
            return env_state
        key = jax.random.fold_in(jax.random.fold_in(self.state.rng, 17), u)
        return self.reassign(env_state, nxt, key)


def ddqn_config_for(cfg: TrainConfig, batch: int) -> Any:
    """The DDQN hyperparameters of a run: Table 1's (the DDQNConfig defaults), the run's beams and
    budget, and ``cfg.num_evals`` log intervals of whole batched steps (about ``num_timesteps``
    agent-steps in all, never a fixed 1000-step chunk)."""
    from mjnav.learn import ddqn

    steps = max(1, math.ceil(cfg.num_timesteps / batch))
    per_log = max(1, min(1000, math.ceil(steps / cfg.num_evals)))
    defaults = ddqn.DDQNConfig()
    return ddqn.DDQNConfig(
        num_beams=cfg.num_beams,
        num_timesteps=cfg.num_timesteps,
        steps_per_log=per_log,
        buffer_size=max(defaults.buffer_size, batch),
    )


def train_ddqn(
    cfg: TrainConfig, *, resume: bool = False, log: Callable[[str], None] = print
) -> tuple[Any, dict[str, Any], list[dict[str, float]]]:
    """Train DDQN on the discrete actions (Table 1: Adam 5e-5, gamma 0.95, batch 64, target every
    250) and write a run that evaluates, ships and loads like a PPO run; returns (state, spec, curve).

    ``progress.jsonl`` gets one record per log interval with the PPO loop's curve keys
    (``agent_steps``, ``episode/goal_rate``, ``loss/total_loss``), so ``mjnav plot algos`` compares.

    Raises:
      ConfigError: ``resume`` (a DDQN run keeps no replay buffer to continue from), a bad ``out``.
    """
    from mjnav.learn import ddqn
    from mjnav.learn.agent_batch import build_batch_env

    if resume:
        raise ConfigError(
            "resume", "DDQN runs cannot be resumed (no replay buffer is saved); start a new --out"
        )
    cfg = _prepare_out(cfg, False, log)
    out = Path(cfg.out)
    env = build_batch_env(cfg)
    dcfg = ddqn_config_for(cfg, env.num_envs)
    spec = runs.ddqn_network_spec(dcfg)
    log(_header(cfg, env))
    records: list[dict[str, float]] = []
    t0 = time.time()
    try:
        runs.write_run_header(out, cfg, spec)
        with (out / "progress.jsonl").open("w") as curve:

            def progress(steps: int, m: dict[str, float]) -> None:
                log(
                    f"  {steps:>12,} agent-steps  loss {m['loss']:.4f}  epsilon "
                    f"{m['epsilon']:.2f}  episodes {m['episodes']:.0f}  success {m['goal_rate']:.3f}"
                )
                rec = {
                    "update": len(records) + 1,
                    "agent_steps": steps,
                    "time/wall_s": time.time() - t0,
                    "episode/goal_rate": m["goal_rate"],
                    "loss/total_loss": m["loss"],
                    **{f"ddqn/{k}": v for k, v in m.items()},
                }
                records.append(rec)
                curve.write(json.dumps(rec) + "\n")
                curve.flush()

            state, _ = ddqn.train(env, dcfg, jax.random.PRNGKey(cfg.seed), progress)
        runs.save_ddqn_run(out, cfg, dcfg, state, env)
    except BaseException:
        if not runs.has_checkpoint(out):
            runs.clear_half_made(out)
        raise
    log(f"stopped after {int(state.env_steps):,} agent-steps")
    return state, spec, records


__all__ = [
    "StopSignals",
    "SuccessTracker",
    "TrainingInterrupted",
    "check_init_from",
    "ddqn_config_for",
    "fault_point",
    "start_from_policy",
    "train",
    "train_ddqn",
]
