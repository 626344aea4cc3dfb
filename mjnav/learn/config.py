"""Training configuration: :class:`TrainConfig` with its range checks, the presets, the Table 1 mapping
onto PPO's batch sizes, and the parsers of the command line's ``--set``, ``--env``, world specs and
agent-step counts. Pure: reads no files, builds no environments."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from mjnav.errors import ConfigError, did_you_mean

ALGOS = ("ppo", "a2c", "ddqn")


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
        which = "AGENTS" if agents is not None and agents < 1 else "INSTANCES"
        raise ConfigError(
            "worlds",
            f"{spec}: {which} must be an integer >= 1 (an entry is NAME[:AGENTS[:INSTANCES]], "
            f"e.g. {parts[0]}:2:4)",
        )
    return parts[0], agents, worlds


def parse_count(text: str) -> int:
    """A positive whole count as people write it: ``2048``, ``1e6``, ``2_000_000``, ``2,000,000``.

    Raises:
      ValueError: not a number, not whole, or below 1 (the message says which).
    """
    cleaned = text.strip().replace("_", "").replace(",", "")
    try:
        number = float(cleaned)
    except ValueError:
        raise ValueError(
            f"expected a positive whole number (2048, 1e6, 2_000_000), got {text!r}"
        ) from None
    if not math.isfinite(number) or number != int(number) or number < 1:
        raise ValueError(f"expected a positive whole number, got {text!r}")
    return int(number)


WORLD_MIXES = ("fixed", "adaptive")


@dataclasses.dataclass
class TrainConfig:
    """A training run; both the CLI's options and the config saved next to the checkpoints.

    Every field is range-checked on construction (:meth:`check`), so a bad value is refused by name
    before anything is built or written.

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
      desired_kl: ``None`` (the paper): Adam at the fixed ``learning_rate``. A number: the
        learning rate starts at ``learning_rate`` and adapts after every minibatch step to keep
        that step's KL divergence between the collecting and the current policy near this value
        (rsl_rl's ``adaptive`` schedule: divided by 1.5 above twice the target, multiplied by 1.5
        below half of it, kept in [1e-5, 1e-2]; see :func:`mjnav.learn.ppo.adapt_learning_rate`).
        A fine-tune whose policy's spread shrinks keeps its steps small this way: at the fixed
        3e-4 the known preset's fine-tune diverged (docs/training.md).
      compute_dtype: arithmetic of the networks' torsos, ``float32`` (the paper) or ``bfloat16``
        (parameters, heads and losses stay float32; about half the SGD time on a GPU).
      lidar_pool: the network's lidar front end: every beam is cast and observed, the torso sees
        the minimum over windows of this many adjacent beams (1 = the paper's full scan; 8 turns
        1081 beams into 136 positions, a 5x smaller policy network for CPU training).
      num_evals: DDQN: progress lines (log intervals) over the run; PPO logs every update.
      success_target: stop once the mean over the trained worlds of each world's success rate
        (over the last ``success_window`` updates) reaches this; the paper stops ``known`` at 0.995.
        ``None`` trains for ``num_timesteps``.
      success_window: updates pooled for ``success_target`` (and the best checkpoint).
      world_mix: how the batch's agent-steps are shared among the worlds: ``fixed`` (every world
        keeps its instances) or ``adaptive`` (instances move to the worlds that fail most; see
        :mod:`mjnav.learn.mix`).
      mix_floor: ``adaptive``: the priority every world keeps however well it does (so no world is
        dropped); a world's priority is ``1 - windowed success + mix_floor``.
      mix_rate: ``adaptive``: the largest fraction of a group's instances that change world after
        one update (their robots restart in the new world; fewer at once keep the batch's
        episodes spread over their phases).
      warmup_steps: steps the worlds run with the starting policy, learned from and counted by
        nothing, before the first update of a run that starts from trained weights (a resume or
        ``init_from``): the robots' episodes are then spread over their phases as in the run,
        instead of all starting together. ``None``: ``max_steps`` (one timeout: the cohort that started together has ended once); 0: none.
      unroll_sgd: write the SGD epochs and minibatches out instead of looping over them in the
        compiled update: the same arithmetic, several times faster on a CPU (XLA:CPU runs loop
        bodies slowly), for a longer compile; on a GPU the loops cost little.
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
    desired_kl: float | None = None
    compute_dtype: str = "float32"
    lidar_pool: int = 1
    num_evals: int = 10
    success_target: float | None = None
    success_window: int = 10
    world_mix: str = "fixed"
    mix_floor: float = 0.05
    mix_rate: float = 0.125
    warmup_steps: int | None = None
    unroll_sgd: bool = False
    env_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    init_from: str | None = None
    seed: int = 0
    out: str = "runs/custom"

    def __post_init__(self) -> None:
        # JSON turns the worlds tuple into a list; the config (and its cache key) holds a tuple.
        if isinstance(self.worlds, list):
            self.worlds = tuple(self.worlds)
        self.check()

    def check(self) -> None:
        """Refuse any field outside its range, naming it (ConfigError)."""
        from mjnav.learn.networks import COMPUTE_DTYPES, check_lidar_pool

        if self.algo not in ALGOS:
            raise ConfigError(
                "algo",
                f"unknown algorithm {self.algo!r} (one of {', '.join(ALGOS)})"
                f"{did_you_mean(self.algo, ALGOS)}",
            )
        if not isinstance(self.worlds, tuple) or not self.worlds:
            raise ConfigError("worlds", "at least one NAME[:AGENTS[:INSTANCES]] entry is needed")
        for name in (
            "worlds_per_entry",
            "num_timesteps",
            "num_beams",
            "max_steps",
            "unroll_length",
            "minibatch_size",
            "num_updates_per_batch",
            "num_evals",
            "success_window",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(name, f"must be an integer >= 1, got {value!r}")
        for entry in self.worlds:
            parse_world_spec(entry, self.worlds_per_entry)

        def number(name: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(name, f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(name, f"must be finite, got {value!r}")
            return float(value)

        if number("learning_rate") <= 0:
            raise ConfigError("learning_rate", f"must be > 0, got {self.learning_rate}")
        if not 0 < number("discounting") <= 1:
            raise ConfigError("discounting", f"must be in (0, 1], got {self.discounting}")
        if not 0 <= number("gae_lambda") <= 1:
            raise ConfigError("gae_lambda", f"must be in [0, 1], got {self.gae_lambda}")
        if number("clipping_epsilon") <= 0:
            raise ConfigError("clipping_epsilon", f"must be > 0, got {self.clipping_epsilon}")
        if number("entropy_cost") < 0:
            raise ConfigError("entropy_cost", f"must be >= 0, got {self.entropy_cost}")
        if self.desired_kl is not None:
            if not 0 < number("desired_kl") <= 1:
                raise ConfigError(
                    "desired_kl", f"must be in (0, 1] (or none), got {self.desired_kl}"
                )
            if self.algo == "ddqn":
                raise ConfigError(
                    "desired_kl", "adapts PPO/A2C's learning rate; DDQN has no policy KL"
                )
        if self.compute_dtype not in COMPUTE_DTYPES:
            raise ConfigError(
                "compute_dtype",
                f"unknown dtype {self.compute_dtype!r} (one of {', '.join(COMPUTE_DTYPES)})"
                f"{did_you_mean(self.compute_dtype, COMPUTE_DTYPES)}",
            )
        check_lidar_pool(self.num_beams, self.lidar_pool)
        if self.world_mix not in WORLD_MIXES:
            raise ConfigError(
                "world_mix",
                f"unknown world mix {self.world_mix!r} (one of {', '.join(WORLD_MIXES)})",
            )
        if self.world_mix == "adaptive" and self.algo == "ddqn":
            raise ConfigError(
                "world_mix", "adaptive is a mix of PPO/A2C's batch; DDQN trains the fixed mix"
            )
        if self.world_mix == "adaptive" and len(self.worlds) < 2:
            raise ConfigError(
                "world_mix",
                f"adaptive shares the batch among worlds, and {self.worlds[0]!r} is the only one; "
                "give two or more --worlds, or --world-mix fixed",
            )
        if not 0 <= number("mix_floor") <= 10:
            raise ConfigError("mix_floor", f"must be in [0, 10], got {self.mix_floor}")
        if not 0 < number("mix_rate") <= 1:
            raise ConfigError("mix_rate", f"must be in (0, 1], got {self.mix_rate}")
        if not isinstance(self.unroll_sgd, bool):
            raise ConfigError("unroll_sgd", f"must be true or false, got {self.unroll_sgd!r}")
        if self.warmup_steps is not None and (
            isinstance(self.warmup_steps, bool)
            or not isinstance(self.warmup_steps, int)
            or self.warmup_steps < 0
        ):
            raise ConfigError(
                "warmup_steps", f"must be an integer >= 0 (or none), got {self.warmup_steps!r}"
            )
        if self.success_target is not None and not 0.0 < number("success_target") <= 1.0:
            raise ConfigError("success_target", f"must be in (0, 1], got {self.success_target}")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not 0 <= self.seed < 2**32
        ):
            raise ConfigError(
                "seed", f"expected a seed, an integer from 0 to {2**32 - 1}, got {self.seed!r}"
            )
        if not isinstance(self.env_overrides, dict):
            raise ConfigError("env_overrides", f"must be a mapping, got {self.env_overrides!r}")
        # PPO/A2C here train the Gaussian (continuous) head; DDQN needs the discrete actions. A
        # mismatch would otherwise surface as a broadcasting error deep inside the env's step.
        space = self.env_overrides.get("action_space")
        if space is not None:
            want = "discrete" if self.algo == "ddqn" else "continuous"
            if space != want:
                raise ConfigError(
                    "env.action_space",
                    f"{self.algo} trains the {want} action space, not {space!r} "
                    "(PPO/A2C are continuous here; --algo ddqn uses the discrete actions)",
                )

    def to_json(self) -> str:
        """The config as the JSON of ``config.json``."""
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


def make_config(preset: str, **overrides: Any) -> TrainConfig:
    """The :class:`TrainConfig` of a preset with overrides (None values are ignored).

    Raises:
      ConfigError: unknown preset, or a field out of range (named).
    """
    if preset not in PRESETS:
        raise ConfigError(
            "preset",
            f"unknown preset {preset!r} (one of {', '.join(PRESETS)}){did_you_mean(preset, PRESETS)}",
        )
    values = dict(PRESETS[preset], preset=preset, out=f"runs/{preset}")
    values.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig(**values)


# Fields a resumed run may change: the budget, the stopping rule and where it lives. Everything
# else would make the curve a different optimisation. init_from only chose the first weights.
RESUME_FREE = ("out", "num_timesteps", "num_evals", "success_target", "success_window", "init_from")


def resume_changes(
    saved: TrainConfig, now: TrainConfig, explicit: tuple[str, ...] = ()
) -> list[str]:
    """The fields (outside :data:`RESUME_FREE` and the ``explicit`` ones of
    :data:`RESUME_SETTABLE`) in which ``now`` differs from the run's ``saved``. A run saved before
    a field existed has its default there."""
    a, b = json.loads(saved.to_json()), json.loads(now.to_json())
    free = RESUME_FREE + tuple(k for k in explicit if k in RESUME_SETTABLE)
    defaults = json.loads(TrainConfig().to_json())
    return sorted(k for k in b if k not in free and a.get(k, defaults.get(k)) != b[k])


def check_resume(
    saved: TrainConfig, now: TrainConfig, where: str, explicit: tuple[str, ...] = ()
) -> None:
    """Refuse to continue the run ``saved`` (its ``config.json`` at ``where``) with ``now``.

    ``explicit``: the fields ``--set`` named; of those, the world mix and the warm-up may change.

    Raises:
      ConfigError: a field other than the budget and the stopping rule differs (names each).
    """
    changed = resume_changes(saved, now, explicit)
    if changed:
        a, b = json.loads(saved.to_json()), json.loads(now.to_json())
        defaults = json.loads(TrainConfig().to_json())
        detail = ", ".join(
            f"{k}: {a.get(k, defaults.get(k))!r} there, {b[k]!r} now" for k in changed
        )
        mix = [k for k in changed if k in RESUME_SETTABLE]
        hint = (
            f"; to change {', '.join(mix)} on resume, say so with --set "
            + " ".join(f"{k}={b[k]}" for k in mix)
            if mix
            else ""
        )
        # Keyed "out": the message starts with the run's file, not with a config field's name.
        raise ConfigError(
            "out",
            f"{where}: the run was trained with other settings ({detail}); --resume continues it "
            "with its own (only --timesteps and the stopping rule may change), or start a new "
            f"--out{hint}",
        )


def resumed_config(saved: TrainConfig, **given: Any) -> TrainConfig:
    """The config that continues ``saved`` with the options a user gave (None: not given;
    ``explicit``: the fields ``--set`` named, which may set a value to None).

    ``--resume`` alone continues the run's own preset, algorithm, worlds and budget; a given option
    equal to the saved value is accepted, a different budget or stopping rule replaces the saved one,
    any other difference is refused (:func:`check_resume`).
    """
    explicit = tuple(given.pop("explicit", ()) or ())
    now = dataclasses.replace(
        saved,
        **{k: v for k, v in given.items() if v is not None or k in explicit},
    )
    where = f"{given['out']}/config.json" if given.get("out") else "the run's config.json"
    check_resume(saved, now, where, explicit)
    return now


def ppo_kwargs(cfg: TrainConfig, num_envs: int) -> dict[str, Any]:
    """Map Table 1 onto brax's PPO arguments for ``num_envs`` agents in the batch.

    Raises:
      ConfigError: ``minibatch_size`` does not split the batch into whole minibatches (names the
        valid choices).
    """
    seqs_per_minibatch = max(1, cfg.minibatch_size // cfg.unroll_length)
    batch_size = min(seqs_per_minibatch, num_envs)
    if num_envs % batch_size:
        divisors = [d for d in range(1, num_envs + 1) if num_envs % d == 0]
        # The choices nearest the one asked for (a long list of divisors helps nobody).
        near = sorted(sorted(divisors, key=lambda d: abs(d - batch_size))[:6])
        choices = ", ".join(str(d * cfg.unroll_length) for d in near)
        raise ConfigError(
            "minibatch_size",
            f"{cfg.minibatch_size} transitions are minibatches of {batch_size} agent-sequences of "
            f"unroll_length {cfg.unroll_length}, which do not split the {num_envs} agents of the "
            f"batch evenly; use unroll_length x a divisor of {num_envs}, e.g. {choices}",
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


# TrainConfig fields that ``--set`` may change (the others have their own options or are derived).
SETTABLE = (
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
    "desired_kl",
    "lidar_pool",
    "success_target",
    "success_window",
    "world_mix",
    "mix_floor",
    "mix_rate",
    "warmup_steps",
    "unroll_sgd",
)

# Fields a resumed run may change when ``--set`` names them explicitly: how the batch is shared
# among the worlds and the warm-up change where experience comes from, not what is optimised.
RESUME_SETTABLE = ("world_mix", "mix_floor", "mix_rate", "warmup_steps", "unroll_sgd")


def parse_config_override(text: str) -> tuple[str, Any]:
    """``FIELD=VALUE`` for a :class:`TrainConfig` hyperparameter (``learning_rate=1e-4``), typed
    like the field's default; a wrong field or value raises ConfigError naming it."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ConfigError("set", f"expected FIELD=VALUE, got {text!r}")
    if key not in SETTABLE:
        raise ConfigError(
            "set",
            f"unknown or fixed field {key!r} (settable: {', '.join(SETTABLE)})"
            f"{did_you_mean(key, SETTABLE)}",
        )
    if key == "world_mix":
        return key, value
    if key == "unroll_sgd":
        flags = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}
        if value.lower() not in flags:
            raise ConfigError(f"set.{key}", f"expected true or false, got {value!r}")
        return key, flags[value.lower()]
    default = getattr(TrainConfig(), key)
    want = int if isinstance(default, int) or key == "warmup_steps" else float
    if key in ("success_target", "warmup_steps", "desired_kl") and value.lower() in (
        "none",
        "null",
    ):
        return key, None
    try:
        number = float(value.replace("_", ""))
        if want is int and number != int(number):
            raise ValueError
        return key, want(number)
    except (ValueError, OverflowError):
        raise ConfigError(f"set.{key}", f"expected {want.__name__}, got {value!r}") from None


def parse_env_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line; VALUE is read as JSON when it parses (numbers, booleans,
    lists), else kept as a string (``dynamics=wheeled``)."""
    from mjnav.sim.env import TRAIN_OWNED_KEYS, check_override

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ConfigError("env", f"expected KEY=VALUE, got {text!r}")
    try:
        parsed: Any = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    # Checked here, where it is known to come from --env: a wrong field, type or a key that the
    # run's own settings own (lidar.num_beams is --set num_beams) is named before anything runs.
    check_override(key, as_config_value(parsed), TRAIN_OWNED_KEYS)
    return key, parsed


def as_config_value(v: Any) -> Any:
    """A JSON value as the env config holds it: lists (the randomization ranges) become tuples."""
    return tuple(v) if isinstance(v, list) else v


__all__ = [
    "ALGOS",
    "PRESETS",
    "RESUME_FREE",
    "RESUME_SETTABLE",
    "WORLD_MIXES",
    "SETTABLE",
    "TrainConfig",
    "as_config_value",
    "check_resume",
    "make_config",
    "parse_config_override",
    "parse_count",
    "parse_env_override",
    "parse_world_spec",
    "ppo_kwargs",
    "resume_changes",
    "resumed_config",
]
