"""Every file of a training run, read and written in one place (PPO, A2C and DDQN alike).

A run directory holds:

* ``config.json`` (:class:`~mjnav.learn.config.TrainConfig`) and ``network.json`` (the network spec:
  :func:`mjnav.learn.networks.default_network_spec` for PPO/A2C, :func:`ddqn_network_spec` for DDQN),
  written once the run has really started;
* ``checkpoints/<update>/`` (Orbax, the last three full train states) and ``best/<update>/`` with
  ``best.json`` (the state of the best windowed training success so far);
* ``progress.jsonl`` (one curve record per update or log interval), ``devices.jsonl``, ``tb/``;
* ``params.msgpack``: the acting weights at the end (PPO ``(normalizer, policy, value)``, DDQN
  ``(normalizer, q)``), and the trained worlds as MJCF.

A shipped policy (:func:`ship_policy`) holds ``config.json``, ``network.json``, ``policy.msgpack`` (no
value network) and ``card.json``. Every file is written through :func:`atomic_write`, so a crash never
leaves half a file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
import tarfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from mjnav.errors import ConfigError, MjnavError
from mjnav.files import atomic_write, tidy_json
from mjnav.learn import ddqn
from mjnav.learn.config import TrainConfig
from mjnav.learn.networks import network_factory_from_spec, observation_size_for

DDQN_SPEC_NAME = "mjnav.lidar_ddqn"
# Files that make a run directory a run; what a failed start may leave and a retry may replace.
RUN_FILES = ("config.json", "network.json", "progress.jsonl", "devices.jsonl", "best.json")
RUN_DIRS = ("checkpoints", "best", "tb")


def check_output_dir(out: str | Path, field: str = "out") -> Path:
    """``out`` as a directory that can be made: refuse a file, or a parent that is a file, up front."""
    out = Path(out)
    for p in (out, *out.parents):  # the nearest folder that exists decides
        if p.exists():
            if not p.is_dir():
                raise ConfigError(field, f"{out}: {p} is a file, not a directory")
            if not os.access(p, os.W_OK):
                raise ConfigError(field, f"{out}: {p} is not writable")
            break
    return out


# ---------------------------------------------------------------------------------------- specs


def ddqn_network_spec(config: ddqn.DDQNConfig) -> dict[str, Any]:
    """The ``network.json`` of a DDQN run: the Q-network and the acting settings of ``config``."""
    return {
        "name": DDQN_SPEC_NAME,
        "version": 1,
        "action_space": "discrete",
        **dataclasses.asdict(config),
    }


def ddqn_config_from_spec(spec: dict[str, Any]) -> ddqn.DDQNConfig:
    """The :class:`~mjnav.learn.ddqn.DDQNConfig` a DDQN ``network.json`` describes."""
    fields = {f.name for f in dataclasses.fields(ddqn.DDQNConfig)}
    try:
        return ddqn.DDQNConfig(**{k: v for k, v in spec.items() if k in fields})
    except TypeError as e:
        raise MjnavError(f"DDQN network spec cannot be read: {e}") from None


def is_ddqn_spec(spec: dict[str, Any]) -> bool:
    """Whether a ``network.json`` describes a DDQN Q-network (else the PPO networks)."""
    return spec.get("name") == DDQN_SPEC_NAME


def spec_observation_size(spec: dict[str, Any]) -> int:
    """The flat observation length a network spec expects."""
    return observation_size_for(int(spec["num_beams"]), int(spec.get("frames", 4)))


def param_template(factory: Callable[..., Any], obs_size: int) -> Any:
    """Abstract (normalizer, policy, value) PPO params of the network, for deserialisation."""
    from brax.training.acme import running_statistics, specs

    nets = factory(obs_size, 2, preprocess_observations_fn=running_statistics.normalize)
    key = jax.random.PRNGKey(0)
    normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    return (normalizer, nets.policy_network.init(key), nets.value_network.init(key))


def _spec_template(spec: dict[str, Any]) -> Any:
    """The params template of any spec: PPO ``(norm, policy, value)`` or DDQN ``(norm, q)``."""
    from brax.training.acme import running_statistics, specs

    obs_size = spec_observation_size(spec)
    if is_ddqn_spec(spec):
        dcfg = ddqn_config_from_spec(spec)
        normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
        return (normalizer, ddqn.make_network(dcfg).init(jax.random.PRNGKey(0)))
    return param_template(network_factory_from_spec(spec), obs_size)


class WeightedPolicy:
    """A network policy ``(obs [A, D], rng) -> action`` whose weights are data, not constants.

    ``apply(params, obs, rng)`` is the network with its weights as an argument and ``params`` the
    weights. A jitted rollout that takes ``params`` as an argument (:mod:`mjnav.eval.rollout`) is
    then one program for every policy of one network: two checkpoints, or two runs, evaluated in
    the same worlds compile once (in this process, and through the compile cache), and no
    program holds megabytes of weights as constants. Calling the policy closes over its weights,
    for every other use.
    """

    def __init__(self, apply: Callable[[Any, jax.Array, jax.Array], jax.Array], params: Any):
        self.apply = apply
        self.params = params

    def __call__(self, obs: jax.Array, rng: jax.Array) -> jax.Array:
        return self.apply(self.params, obs, rng)


def make_policy(
    spec: dict[str, Any], params: Any, observation_size: int, deterministic: bool = True
) -> WeightedPolicy:
    """A policy ``(obs [A, D], rng) -> action`` from saved ``params`` and their network ``spec``.

    PPO/A2C: the Gaussian (or categorical) head, its mode when ``deterministic``. DDQN: greedy on the
    Q-values when ``deterministic``, else epsilon-greedy; actions are discrete indices.
    """
    if is_ddqn_spec(spec):
        make = ddqn.make_policy(ddqn_config_from_spec(spec))

        def act_q(p: Any, obs: jax.Array, rng: jax.Array) -> jax.Array:
            return make(p, deterministic=deterministic)(obs, rng)[0]

        return WeightedPolicy(act_q, tuple(params[:2]))

    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    factory = network_factory_from_spec(spec)
    nets = factory(observation_size, 2, preprocess_observations_fn=running_statistics.normalize)
    make = ppo_networks.make_inference_fn(nets)

    def act(p: Any, obs: jax.Array, rng: jax.Array) -> jax.Array:
        return make(p, deterministic=deterministic)(obs, rng)[0]

    return WeightedPolicy(act, params)


# ---------------------------------------------------------------------------- run files


def load_config(run: str | Path) -> TrainConfig:
    """A run's ``config.json`` (MjnavError naming the file if missing or corrupt)."""
    f = Path(run) / "config.json"
    try:
        return TrainConfig(**json.loads(f.read_text()))
    except OSError as e:
        raise MjnavError(f"{f}: cannot be read ({e.strerror or e})") from None
    except (json.JSONDecodeError, TypeError) as e:
        raise MjnavError(f"{f}: corrupt run file: {e}") from None


def load_spec(run: str | Path) -> dict[str, Any]:
    """A run's ``network.json`` (MjnavError naming the file if missing or corrupt)."""
    f = Path(run) / "network.json"
    try:
        return json.loads(f.read_text())
    except OSError as e:
        raise MjnavError(f"{f}: cannot be read ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise MjnavError(f"{f}: corrupt run file: {e}") from None


def write_run_header(out: str | Path, cfg: TrainConfig, spec: dict[str, Any]) -> None:
    """Write ``config.json`` and ``network.json``: the run has started (its settings are fixed)."""
    out = Path(out)
    atomic_write(out / "config.json", cfg.to_json())
    atomic_write(out / "network.json", json.dumps(spec, indent=1))


def save_params(out: str | Path, params: Any, name: str = "params.msgpack") -> Path:
    """Write a params tuple as flax msgpack."""
    from flax import serialization

    return atomic_write(Path(out) / name, serialization.to_bytes(jax.device_get(params)))


def save_run(
    out: str | Path,
    cfg: TrainConfig,
    params: Any,
    spec: dict[str, Any],
    records: list[dict[str, Any]] | None,
    env: Any = None,
) -> Path:
    """Write params (msgpack), network spec, resolved config, curve and world MJCFs into ``out``.

    ``records`` None keeps the ``progress.jsonl`` the training loop appended; ``env`` (an agent batch)
    adds each trained world as MJCF, so it can be reopened in the MuJoCo viewer.
    """
    out = Path(out)
    save_params(out, params)
    write_run_header(out, cfg, spec)
    if records is not None:
        atomic_write(out / "progress.jsonl", "".join(json.dumps(r) + "\n" for r in records))
    if env is not None:
        for slot in env.slots:
            e = slot.env
            xml = e.export_spec(seed=cfg.seed).to_xml()  # with the keyframe 'start'
            atomic_write(out / f"world_{e.world.name}_{e.num_agents}.xml", xml)
    return out


def policy_dir_problem(path: str | Path) -> str | None:
    """What keeps ``path`` from being a run or policy folder, in one wording for every command that
    takes one (``eval``, ``export-policy``, ``export-onnx``, ``replay``, ``train --init-from``);
    None where it is one. Cheap (reads no weights), so commands check it before any work."""
    path = Path(path)
    if path.is_file():
        kind = f"a {path.suffix} file" if path.suffix else "a file"
        return (
            f"{path}: {kind}, not a run or policy folder (pass the folder that `mjnav train` or "
            "`mjnav ship-policy` wrote; .npz and .onnx exports run a policy outside mjnav)"
        )
    if not path.is_dir():
        return f"{path}: run or policy folder not found"
    missing = [n for n in ("config.json", "network.json") if not (path / n).is_file()]
    weights = ("params.msgpack", "policy.msgpack", "checkpoints")
    if missing or not any((path / n).exists() for n in weights):
        what = ", ".join(missing) if missing else "params.msgpack, policy.msgpack or checkpoints/"
        return (
            f"{path}: not a run or policy folder (no {what}; a policy folder holds config.json, "
            "network.json and params.msgpack or policy.msgpack)"
        )
    return None


def check_policy_dir(path: str | Path) -> Path:
    """``path`` as a run or policy folder, else MjnavError in :func:`policy_dir_problem`'s words."""
    problem = policy_dir_problem(path)
    if problem:
        raise MjnavError(problem)
    return Path(path)


def _default_note(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def load_run(
    path: str | Path, note: Callable[[str], None] | None = None
) -> tuple[TrainConfig, dict[str, Any], Any]:
    """Read a saved run or shipped policy: (config, network spec, params).

    A training run holds ``params.msgpack`` (PPO: normalizer, policy, value; DDQN: normalizer, Q); a
    shipped policy only ``policy.msgpack`` (normalizer and policy), which is all acting needs. A run
    stopped before its end (killed, or still training) has neither: its newest checkpoint that
    reads back is used, and ``note`` (default: a line on stderr) says which update.

    Raises:
      MjnavError: a file is missing or cannot be read (names the file); ``path`` may choose a
        checkpoint as :func:`resolve_run` reads it (``RUN@best``).
    """
    run = resolve_run(path, note)
    return run.config, run.spec, run.params()


# ------------------------------------------------------------------------ choosing weights

# What may follow ``@`` in a policy argument (``runs/R@best``), besides an update number.
CHECKPOINT_WORDS = ("best", "latest")
CHECKPOINT_HELP = "RUN, RUN@best, RUN@latest or RUN@UPDATE"


@dataclasses.dataclass
class RunWeights:
    """A run or shipped-policy folder with the weights a user chose, read once.

    ``arg`` is what the user typed (``runs/R@best``), ``path`` the folder, ``choice`` what followed
    ``@`` (``""`` for none, ``best``, ``latest`` or an update), ``source`` the file or checkpoint the
    weights come from (``params.msgpack``, ``checkpoints/143``, ``best/140``), ``update`` and
    ``agent_steps`` the training they hold (None where the run does not say). The params are read
    on first use of :meth:`params` (a check of the spec needs none).
    """

    arg: str
    path: Path
    choice: str
    config: TrainConfig
    spec: dict[str, Any]
    source: str
    update: int | None
    agent_steps: int | None
    _params: Any = dataclasses.field(default=None, repr=False)

    @property
    def num_beams(self) -> int:
        """The lidar beams the network reads."""
        return int(self.spec.get("num_beams", self.config.num_beams))

    @property
    def action_space(self) -> str:
        """``continuous`` or ``discrete`` (a DDQN run)."""
        space = self.spec.get("action_space", "continuous")
        return space if space in ("continuous", "discrete") else "continuous"

    def params(self) -> Any:
        """The acting params (read from :attr:`source` once)."""
        if self._params is None:
            self._params = _read_weights(self.path, self.source, self.spec)
        return self._params

    def loaded_line(self) -> str:
        """One line saying which weights were loaded: ``policy runs/R: update 143, 1,234 agent-steps
        (checkpoints/143)``."""
        trained = "update unknown" if self.update is None else f"update {self.update}"
        if self.agent_steps is not None:
            trained += f", {self.agent_steps:,} agent-steps"
        return f"policy {self.arg}: {trained} ({self.path / self.source})"


def split_checkpoint(arg: str) -> tuple[str, str]:
    """``runs/R@best`` -> ``("runs/R", "best")``; a folder whose name holds ``@`` stays whole."""
    if "@" not in arg or Path(arg).is_dir():
        return arg, ""
    head, _, choice = arg.rpartition("@")
    return head, choice.strip()


def _kept_steps(directory: Path) -> list[int]:
    """The update numbers of the checkpoints in ``directory`` (no Orbax: a listing)."""
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit())


def _kept_words(path: Path) -> str:
    """What ``path`` keeps, for a message: ``checkpoints 120, 130, 143 and best 140``."""
    steps, best = _kept_steps(path / "checkpoints"), read_best(path)
    parts = [f"checkpoints {', '.join(map(str, steps))}"] if steps else []
    if best is not None and "update" in best:
        parts.append(f"best {best['update']}")
    return " and ".join(parts) if parts else "no checkpoints"


def _inside_run(arg: str) -> str | None:
    """The ``RUN@...`` spelling of a folder inside a run (``runs/R/best`` -> ``runs/R@best``,
    ``runs/R/checkpoints/143`` -> ``runs/R@143``, ``runs/R/checkpoints`` -> ``runs/R@latest``),
    else None."""
    p = Path(arg)
    if p.name in ("best", "checkpoints") and (p.parent / "config.json").is_file():
        return f"{p.parent}@{'best' if p.name == 'best' else 'latest'}"
    if p.name.isdigit() and p.parent.name in ("best", "checkpoints"):
        run = p.parent.parent
        if (run / "config.json").is_file():
            return f"{run}@{'best' if p.parent.name == 'best' else p.name}"
    return None


def _curve_record(path: Path, update: int | None) -> dict[str, Any]:
    """The curve record of ``update`` (the last one for None), ``{}`` if the run has none."""
    recs = read_curve(path / "progress.jsonl")
    if update is None:
        return recs[-1] if recs else {}
    return next((r for r in recs if r.get("update") == update), {})


def _final_training(path: Path) -> tuple[int | None, int | None]:
    """``(update, agent_steps)`` of a folder's final weights: a run's last curve record, a shipped
    policy's card (``last_update``)."""
    rec = _curve_record(path, None)
    if not rec:
        try:
            card = json.loads((path / "card.json").read_text())
        except (OSError, ValueError):
            card = {}
        rec = card.get("last_update", {}) if isinstance(card, dict) else {}
    update, steps = rec.get("update"), rec.get("agent_steps")
    return (
        None if update is None else int(update),
        None if steps is None else int(steps),
    )


def _best(path: Path, arg: str) -> tuple[str, int, int | None]:
    """``(source, update, agent_steps)`` of a run's best-by-success checkpoint."""
    best = read_best(path)
    if best is None or "update" not in best or not (path / "best").is_dir():
        raise MjnavError(
            f"{arg}: {path} has no best checkpoint (best.json and best/); it keeps "
            f"{_kept_words(path)}"
        )
    update = int(best["update"])
    steps = best.get("agent_steps", _curve_record(path, update).get("agent_steps"))
    return f"best/{update}", update, None if steps is None else int(steps)


def _numbered(path: Path, arg: str, choice: str) -> tuple[str, int, int | None]:
    """``(source, update, agent_steps)`` of ``checkpoints/<choice>``."""
    if not choice.isdigit():
        raise MjnavError(
            f"{arg}: unknown checkpoint {choice!r} after @; expected {CHECKPOINT_HELP} "
            "(e.g. runs/R@best)"
        )
    update = int(choice)
    if update not in _kept_steps(path / "checkpoints"):
        raise MjnavError(
            f"{arg}: {path} has no checkpoint of update {update}; it keeps {_kept_words(path)}"
        )
    steps = _curve_record(path, update).get("agent_steps")
    return f"checkpoints/{update}", update, None if steps is None else int(steps)


def _latest(path: Path, arg: str, explicit: bool, note: Callable[[str], None]) -> RunWeights:
    """The newest checkpoint of ``path`` that reads back, params read (a damaged newer one is
    said and skipped). Without ``explicit`` (``RUN`` of a run stopped before its end) ``note``
    also says that the run has no final weights, as it always has."""
    if explicit and not _kept_steps(path / "checkpoints"):
        raise MjnavError(
            f"{arg}: {path} keeps no checkpoints (a shipped policy or a finished DDQN run has "
            f"none; pass {path} for its final weights)"
        )
    shown = note if not explicit else (lambda s: note(s) if "skipped" in s else None)
    update, params = newest_checkpoint_params(path, shown)
    steps = _curve_record(path, update).get("agent_steps")
    cfg, spec = load_config(path), load_spec(path)
    return RunWeights(
        arg, path, "latest", cfg, spec, f"checkpoints/{update}", update,
        None if steps is None else int(steps), params,
    )  # fmt: skip


def holds_value(arg: str | Path) -> bool:
    """Whether the weights ``arg`` names (as :func:`resolve_run` reads it) include PPO's value
    network: a training run's params and checkpoints do, a shipped policy (``policy.msgpack``)
    does not."""
    return resolve_run(arg, note=lambda s: None).source != "policy.msgpack"


def resolve_run(arg: str | Path, note: Callable[[str], None] | None = None) -> RunWeights:
    """A policy argument naming a run or shipped-policy folder (``RUN``, ``RUN@best``,
    ``RUN@latest``, ``RUN@143``) as :class:`RunWeights`: folder, settings and spec read, the weights
    chosen (read on use, except for ``latest``, which reads them to find the newest that reads
    back). ``RUN`` alone is its final weights, else (a run still training or killed) its newest
    checkpoint, said through ``note`` (default: a line on stderr).

    Raises:
      MjnavError: in the user's words: a file or a missing folder, a folder inside a run (with the
        ``@`` spelling that chooses it), no such checkpoint (with the ones kept), a corrupt file.
    """
    text = str(arg)
    head, choice = split_checkpoint(text)
    path = Path(head)
    if (hint := _inside_run(head)) is not None:
        raise MjnavError(f"{text}: a folder inside a run; pass {hint} to use those weights")
    check_policy_dir(path)
    if choice == "" and not any((path / n).is_file() for n in ("params.msgpack", "policy.msgpack")):
        return _latest(path, text, False, note or _default_note)
    if choice == "latest":
        return _latest(path, text, True, note or _default_note)
    if choice == "":
        source = "params.msgpack" if (path / "params.msgpack").is_file() else "policy.msgpack"
        update, steps = _final_training(path)
    elif choice == "best":
        source, update, steps = _best(path, text)
    else:
        source, update, steps = _numbered(path, text, choice)
    return RunWeights(text, path, choice, load_config(path), load_spec(path), source, update, steps)


def _read_weights(path: Path, source: str, spec: dict[str, Any]) -> Any:
    """The acting params of ``path/source`` (a msgpack file or a checkpoint)."""
    from flax import serialization

    folder, _, step = source.partition("/")
    if step:
        return params_from_checkpoint(path, int(step), folder=folder)
    try:
        template = _spec_template(spec)
    except ConfigError as e:
        raise MjnavError(f"{path / 'network.json'}: {e}") from None
    if source == "policy.msgpack":
        template = template[:2]
    try:
        return serialization.from_bytes(template, (path / source).read_bytes())
    except Exception as e:  # msgpack raises several types for corrupt or mismatched data
        raise MjnavError(f"{path / source}: cannot be read as this network's params: {e}") from None


def newest_checkpoint_params(
    run: str | Path, note: Callable[[str], None] = _default_note
) -> tuple[int, tuple[Any, Any, Any]]:
    """``(update, (normalizer, policy, value))`` of the newest checkpoint of ``run/checkpoints``
    that reads back, for a run without final weights (killed, or still training). A checkpoint cut
    off mid-write (an Orbax tmp folder) is never one of them; a damaged newer one is said and
    skipped, as ``--resume`` skips it. ``note`` gets one line naming the update used.

    Raises:
      MjnavError: no checkpoint reads back (names the folder).
    """
    run = Path(run)
    directory = run / "checkpoints"
    steps = sorted(checkpoint_manager(directory).all_steps(), reverse=True)
    for step in steps:
        try:
            params = params_from_checkpoint(run, step)
        except MjnavError as e:
            note(f"{e}; skipped (damaged)")
            continue
        rec = next((r for r in read_curve(run / "progress.jsonl") if r.get("update") == step), {})
        trained = f", {int(rec['agent_steps']):,} agent-steps" if "agent_steps" in rec else ""
        note(
            f"{run}: no params.msgpack (the run stopped before its end, or is still training); "
            f"using its newest checkpoint that reads back, update {step}{trained}"
        )
        return step, params
    raise MjnavError(
        f"{directory}: no checkpoint that reads back ({len(steps)} found); "
        "the run has no weights to use"
    )


def has_checkpoint(out: str | Path) -> bool:
    """Whether ``out`` holds learning worth keeping: a checkpoint or final params."""
    out = Path(out)
    ckpt = out / "checkpoints"
    steps = ckpt.is_dir() and any(p.name.isdigit() for p in ckpt.iterdir())
    return bool(steps) or (out / "params.msgpack").is_file()


def is_half_made(out: str | Path) -> bool:
    """Whether ``out`` holds a run that started and never reached a checkpoint (killed, or crashed
    before its first one): readable config.json and network.json of a run, nothing learned."""
    out = Path(out)
    if has_checkpoint(out):
        return False
    try:
        cfg = json.loads((out / "config.json").read_text())
        json.loads((out / "network.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(cfg, dict) and {"algo", "worlds", "num_timesteps"} <= set(cfg)


def clear_half_made(out: str | Path) -> list[str]:
    """Remove the files of a run that never reached a checkpoint (a failed or killed start), so
    the corrected retry can use the folder. Never touches a run with a checkpoint or final params,
    nor files that are not a run's. Returns the names removed."""
    out = Path(out)
    if has_checkpoint(out):
        raise MjnavError(f"{out}: holds checkpoints; refusing to clear it")
    removed = []
    for name in RUN_FILES:
        if (out / name).is_file():
            (out / name).unlink()
            removed.append(name)
    for name in RUN_DIRS:
        if (out / name).is_dir():
            shutil.rmtree(out / name)
            removed.append(name + "/")
    for f in out.glob("world_*.xml"):
        f.unlink()
        removed.append(f.name)
    return removed


def read_curve(path: str | Path) -> list[dict[str, Any]]:
    """The records of a ``progress.jsonl`` (a line cut by a crash is skipped)."""
    path = Path(path)
    if not path.exists():
        return []
    recs = []
    for line in path.read_text().splitlines():
        try:
            recs.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return recs


def truncate_curve(path: str | Path, last_update: int) -> None:
    """Drop curve lines written after the checkpoint a run resumes from (they are recomputed)."""
    path = Path(path)
    if not path.exists():
        return
    keep = [r for r in read_curve(path) if r.get("update", 0) <= last_update]
    atomic_write(path, "".join(json.dumps(r) + "\n" for r in keep))


# ---------------------------------------------------------------------------- checkpoints


def checkpoint_manager(directory: str | Path, max_to_keep: int = 3) -> Any:
    """The Orbax manager of a run's ``checkpoints/`` (or ``best/``) folder."""
    import jax
    import orbax.checkpoint as ocp

    # Under jax.distributed every process keeps its own manager (process 0 the run's, the others
    # a scratch copy's): no barriers with processes that never call it.
    me = jax.process_index()
    # Barrier names of their own: the processes' managers save the same steps at the same time,
    # and one barrier name with two different process sets never completes.
    local = ocp.options.MultiprocessingOptions(
        primary_host=me, active_processes={me}, barrier_sync_key_prefix=f"mjnav-process{me}"
    )
    # The folder is made here: the device's newer Orbax raises NotImplementedError for
    # ``create=True`` together with ``active_processes`` (0.12.13, pinned here, accepts both).
    root = Path(directory).resolve()
    root.mkdir(parents=True, exist_ok=True)
    manager = ocp.CheckpointManager(
        root,
        options=ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=False, multiprocessing_options=local
        ),
    )
    if jax.process_count() == 1:
        return manager
    from mjnav.learn.distributed import LocalCheckpointManager

    return LocalCheckpointManager(manager)


def clean_checkpoint_tmp(directory: str | Path) -> list[str]:
    """Delete ``*.orbax-checkpoint-tmp*`` folders a kill left in the middle of a save (Orbax renames
    a checkpoint into place only when it is complete, so these never hold a usable state)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for p in directory.glob("*.orbax-checkpoint-tmp*"):
        shutil.rmtree(p) if p.is_dir() else p.unlink()
        removed.append(p.name)
    return removed


# What a storage library's error appends that says nothing to a user: TensorStore's "See full
# TensorStore details: <bound method pybind11_...spec of TensorStore({...})>", object reprs.
_ERROR_NOISE = re.compile(
    r"\s*See full TensorStore details:.*$|<bound method [^>]*>?|<[\w.]+ object at 0x[0-9a-f]+>"
)


def _short(e: BaseException, limit: int = 240) -> str:
    """The first line of a storage library's (often very long) error and of the error that caused
    it (the cause names the file and the fault), without object reprs, cut to ``limit``
    characters."""
    parts: list[str] = []
    cause: BaseException | None = e
    while cause is not None and len(parts) < 2:
        lines = str(cause).strip().splitlines()
        text = _ERROR_NOISE.sub("", lines[0] if lines else "").strip().rstrip(".:").strip()
        if text and text not in parts:
            parts.append(text)
        cause = cause.__cause__
    text = ": ".join(parts) or type(e).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def restore_latest_intact(
    out: str | Path, target: Any, log: Callable[[str], None] = print
) -> tuple[Any, int | None]:
    """Restore the newest readable checkpoint of ``out/checkpoints`` into the structure of ``target``.

    A checkpoint that cannot be read while an older one can is damaged (files truncated by a kill or
    a full disk): it is said so, moved to ``out/damaged/<step>`` (kept, not deleted), and the older
    one is used. Returns ``(state, step)``, ``(target, None)`` if there is no checkpoint.

    Raises:
      MjnavError: no checkpoint can be restored (another network's, or all damaged; names the step).
    """
    import orbax.checkpoint as ocp

    out = Path(out)
    ckpt = out / "checkpoints"
    for name in clean_checkpoint_tmp(ckpt):
        log(f"removed {ckpt / name} (a checkpoint save cut off by a kill)")
    manager = checkpoint_manager(ckpt)
    steps = sorted(manager.all_steps(), reverse=True)
    if not steps:
        return target, None
    failures: list[tuple[int, Exception]] = []
    for step in steps:
        try:
            state = manager.restore(step, args=ocp.args.StandardRestore(target))
        except Exception as e:  # damaged or foreign files: try the next older checkpoint
            failures.append((step, e))
            continue
        for bad, e in failures:
            dest = out / "damaged" / str(bad)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(ckpt / str(bad)), str(dest))
            log(
                f"{ckpt / str(bad)}: damaged checkpoint ({_short(e)}); moved to {dest}, "
                f"resuming from update {step}"
            )
        return state, step
    step, e = failures[0]
    raise MjnavError(
        f"{ckpt / str(step)}: cannot restore into this network (damaged, or another network's "
        f"checkpoint; no older one restores either): {_short(e)}"
    )


def params_from_checkpoint(
    run: str | Path, step: int | None = None, folder: str = "checkpoints"
) -> tuple[Any, Any, Any]:
    """``(normalizer, policy, value)`` params of a run's Orbax checkpoint (default: the latest).

    For runs still training or stopped before their final ``params.msgpack``; ``folder="best"``
    reads the best-by-success checkpoint. The checkpoint is read without building the environment
    (the network spec gives the structure).
    """
    import orbax.checkpoint as ocp
    from flax import serialization

    run = Path(run)
    spec = load_spec(run)
    directory = run / folder
    if not directory.is_dir():
        raise MjnavError(f"{directory}: no such checkpoint folder")
    manager = checkpoint_manager(directory)
    step = manager.latest_step() if step is None else step
    if step is None:
        raise MjnavError(f"{directory}: no checkpoint")
    try:
        raw = manager.restore(step, args=ocp.args.StandardRestore())
        template = _spec_template(spec)
        return (
            serialization.from_state_dict(template[0], raw["normalizer_params"]),
            serialization.from_state_dict(template[1], raw["params"]["policy"]),
            serialization.from_state_dict(template[2], raw["params"]["value"]),
        )
    except Exception as e:  # corrupt or foreign checkpoint: one line naming it
        raise MjnavError(
            f"{directory / str(step)}: cannot be read as this network: {_short(e)}"
        ) from None


def read_best(out: str | Path) -> dict[str, Any] | None:
    """``best.json`` of a run (``update``, ``agent_steps``, ``success``), None if it has none."""
    f = Path(out) / "best.json"
    try:
        return json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def write_best(out: str | Path, record: dict[str, Any]) -> None:
    """Write ``best.json`` (after the best checkpoint it describes is complete)."""
    atomic_write(Path(out) / "best.json", tidy_json(record))  # float32 noise rounded away


# ------------------------------------------------------------------------- DDQN runs


def save_ddqn_run(
    out: str | Path, cfg: TrainConfig, dcfg: ddqn.DDQNConfig, state: ddqn.TrainState, env: Any
) -> Path:
    """Write a finished DDQN run: its acting weights ``(normalizer, q)`` as ``params.msgpack``, the
    Q-network spec as ``network.json`` and the config, so eval, ship-policy and load_run read it
    like a PPO run (the curve is appended by the loop)."""
    params = (state.normalizer_params, state.params)
    return save_run(out, cfg, params, ddqn_network_spec(dcfg), None, env)


# ------------------------------------------------------------------------- shipping, packing


def _refuse_existing(dest: Path, force: bool, what: str) -> None:
    if dest.exists() and not dest.is_dir():
        raise ConfigError("out", f"{dest}: is a file, not a folder")
    if dest.is_dir() and any(dest.iterdir()) and not force:
        raise ConfigError(
            "out", f"{dest}: already holds {what}; choose another folder or pass --force"
        )


def ship_policy(
    run: str | Path,
    dest: str | Path,
    card: dict[str, Any] | None = None,
    *,
    force: bool = False,
    best: bool = False,
) -> Path:
    """Copy a run's acting part into ``dest``: config, network spec, ``policy.msgpack`` (normalizer
    and policy, no value network: half the size) and ``card.json`` (where it came from).

    ``best`` ships the best-by-success checkpoint (``best/``) instead of the final weights, as
    ``run`` = ``RUN@best`` does (any choice of :func:`resolve_run`: ``RUN@143``). A run still
    training (no ``params.msgpack``) ships its newest checkpoint that reads back. The card
    holds ``card`` plus the run's curve record of the weights shipped (agent-steps, wall time,
    success).

    Raises:
      ConfigError: ``dest`` is not empty and ``force`` is off (nothing is overwritten).
      MjnavError: the run or its files are missing or corrupt (names the file).
    """
    dest = Path(dest)
    _refuse_existing(dest, force, "files (a policy?)")
    text = str(run)
    weights = resolve_run(f"{text}@best" if best and "@" not in text else text)
    run, best = weights.path, weights.choice == "best"
    cfg, spec, params = weights.config, weights.spec, weights.params()
    upto = weights.update if "/" in weights.source else None  # a checkpoint, not final weights
    save_params(dest, tuple(params[:2]), "policy.msgpack")
    write_run_header(dest, cfg, spec)
    info: dict[str, Any] = {"source_run": str(run)}
    if best:
        info["best"] = read_best(run)
    recs = read_curve(run / "progress.jsonl")
    if upto is not None:  # the record of the checkpoint shipped
        recs = [r for r in recs if r.get("update", 0) <= upto]
        info["checkpoint"] = upto
    if recs:
        keep = ("update", "agent_steps", "time/wall_s", "episode/goal_rate")
        info["last_update"] = {
            k: v for k, v in recs[-1].items() if k in keep or k.startswith(("world/", "success/"))
        }
    info.update(card or {})
    atomic_write(dest / "card.json", tidy_json(info) + "\n")  # float32 noise rounded away
    return dest


def _newest_readable(directory: Path, log: Callable[[str], None]) -> int | None:
    """The newest checkpoint step of ``directory`` whose arrays read back (a damaged newer one is
    said and skipped, as ``--resume`` skips it); None if none reads."""
    import orbax.checkpoint as ocp

    if not directory.is_dir():
        return None
    manager = checkpoint_manager(directory)
    for step in sorted(manager.all_steps(), reverse=True):
        try:
            manager.restore(step, args=ocp.args.StandardRestore())
        except Exception as e:  # damaged: the older one is packed, as a resume would use it
            log(f"{directory / str(step)}: damaged checkpoint ({_short(e)}); not packed")
            continue
        return step
    return None


def pack_run(
    run: str | Path, dest: str | Path, log: Callable[[str], None] = print
) -> tuple[Path, list[str]]:
    """Pack what continuing ``run`` elsewhere needs into one ``.tar.gz``: config.json, network.json,
    progress.jsonl, devices.jsonl, best.json, params.msgpack, the newest checkpoint that reads back
    (each is restored once to verify it; a damaged newer one is said and left out, as ``--resume``
    would skip it) and the best one.

    Members sit under the run's folder name, so ``tar xzf FILE -C DIR`` gives ``DIR/<run name>``,
    which ``mjnav train --out DIR/<run name> --resume`` continues (on any device count).
    Returns ``(archive, members)``.

    Raises:
      ConfigError: ``dest`` exists (nothing is overwritten) or its folder cannot be written.
      MjnavError: ``run`` has no config.json or no checkpoint.
    """
    run, dest = Path(run), Path(dest)
    if dest.exists():
        raise ConfigError("out", f"{dest}: already exists; choose another file")
    check_output_dir(dest.parent)
    if not (run / "config.json").is_file():
        raise MjnavError(f"{run}: not a training run (no config.json)")
    if load_config(run).algo == "ddqn":
        raise MjnavError(
            f"{run}: a DDQN run, which cannot be continued (it keeps no replay buffer), so there "
            "is nothing to pack; `mjnav ship-policy` copies its policy"
        )
    latest = _newest_readable(run / "checkpoints", log)
    if latest is None:
        raise MjnavError(f"{run}/checkpoints: no checkpoint to pack (none that reads back)")
    members = [n for n in (*RUN_FILES, "params.msgpack") if (run / n).is_file()]
    members.append(f"checkpoints/{latest}")
    best = read_best(run)
    if best is not None and (run / "best" / str(best["update"])).is_dir():
        if _newest_readable(run / "best", log) == int(best["update"]):
            members.append(f"best/{best['update']}")
    top = run.resolve().name
    tmp = dest.with_name(dest.name + ".tmp")
    try:
        with tarfile.open(tmp, "w:gz") as tar:
            for m in members:
                tar.add(run / m, arcname=f"{top}/{m}")
        os.replace(tmp, dest)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ConfigError("out", f"{dest}: cannot be written ({e.strerror or e})") from None
    return dest, members


__all__ = [
    "DDQN_SPEC_NAME",
    "atomic_write",
    "check_output_dir",
    "check_policy_dir",
    "CHECKPOINT_HELP",
    "CHECKPOINT_WORDS",
    "RunWeights",
    "checkpoint_manager",
    "clean_checkpoint_tmp",
    "clear_half_made",
    "ddqn_config_from_spec",
    "ddqn_network_spec",
    "has_checkpoint",
    "holds_value",
    "is_half_made",
    "is_ddqn_spec",
    "load_config",
    "load_run",
    "load_spec",
    "make_policy",
    "WeightedPolicy",
    "newest_checkpoint_params",
    "pack_run",
    "param_template",
    "policy_dir_problem",
    "params_from_checkpoint",
    "read_best",
    "read_curve",
    "resolve_run",
    "restore_latest_intact",
    "split_checkpoint",
    "save_ddqn_run",
    "save_params",
    "save_run",
    "ship_policy",
    "spec_observation_size",
    "truncate_curve",
    "write_best",
    "write_run_header",
]
