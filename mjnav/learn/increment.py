"""Training in increments that fit a borrowed GPU: a compact run state, the XLA compile cache, phase times.

A device call returns only a few files of limited size, and a call may be taken back at any moment.
A run therefore keeps, beside its Orbax checkpoints, a *compact state* in a folder of its own
(``mjnav train --state DIR``), rewritten at every checkpoint:

* ``state.msgpack``: the normaliser, the policy and value weights (float32), the agent-step count and
  the RNG: everything that changes the next update except Adam's moments;
* ``opt.msgpack``: Adam's moments in bfloat16 (half the size of float32; a restart with them keeps the
  step sizes of the run instead of re-estimating them from zero);
* ``run.tar.gz``: the small run files (``config.json``, ``network.json``, ``progress.jsonl``,
  ``best.json``, ``devices.jsonl``) and ``state.json``, which names the update, the versions and the
  SHA-256 of the two weight files, so a half-copied state is refused instead of resumed;
* ``xla-<card>.tar.xz``: JAX's persistent compilation cache of this card (written after the first
  update), so the next call on the same kind of card loads the compiled update instead of compiling.

At the known preset's shapes (1081 beams) the four files are about 12, 12, < 1 and 10-15 MB:
:data:`RETURN_LIMITS` is what a device call brings back, tested in CI.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tarfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.errors import ConfigError, MjnavError
from mjnav.files import atomic_write

STATE_FORMAT = 1
STATE_FILE, OPT_FILE, RUN_ARCHIVE, STATE_META = (
    "state.msgpack",
    "opt.msgpack",
    "run.tar.gz",
    "state.json",
)
# The small run files carried in run.tar.gz (the weights travel as the two msgpack files).
SMALL_RUN_FILES = ("config.json", "network.json", "progress.jsonl", "best.json", "devices.jsonl")
# What one device call brings back for the next one: at most 4 files of 15 MiB, 48 MiB together.
RETURN_LIMITS = {"files": 4, "file_bytes": 15 * 2**20, "total_bytes": 48 * 2**20}


# ----------------------------------------------------------------------------- phase times


class PhaseClock:
    """Logs each start-up phase with its own and the cumulative wall time, line by line.

    A run killed in a phase still said where it was: ``[  41.2 s] worlds built (11 worlds) 3.9 s``.
    The clock starts at the process start where the platform tells it (Linux ``/proc``), so the
    first line includes the imports.
    """

    def __init__(self, log: Callable[[str], None] = print, prefix: str = "") -> None:
        self.log = log
        self.prefix = prefix
        self.t0 = process_start_time()
        self.last = self.t0
        self.phases: dict[str, float] = {}

    def mark(self, phase: str, detail: str = "") -> float:
        """End ``phase`` now: log it, record its seconds in :attr:`phases`, return them."""
        now = time.time()
        took = now - self.last
        self.last = now
        self.phases[phase] = round(took, 3)
        extra = f" ({detail})" if detail else ""
        self.log(f"{self.prefix}[{now - self.t0:7.1f} s] {phase}{extra}: {took:.1f} s")
        return took

    def elapsed(self) -> float:
        """Seconds since the clock's start (the process start)."""
        return time.time() - self.t0


def process_start_time() -> float:
    """The wall-clock time this process started (Linux), else now."""
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return time.time() - uptime + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.time()


# ----------------------------------------------------------------------------- compile cache


def card_name() -> str:
    """A file-name-safe name of the first accelerator (``nvidia-h100-80gb-hbm3``; ``cpu`` on a CPU)."""
    d = jax.devices()[0]
    kind = d.device_kind if d.platform != "cpu" else "cpu"
    return re.sub(r"[^a-z0-9]+", "-", kind.lower()).strip("-") or d.platform


def enable_compile_cache(directory: str | Path) -> Path:
    """Use JAX's persistent compilation cache in ``directory`` (every program, however fast it
    compiled: the known preset's many small start-up programs add up on a GPU).

    The cache serves from any folder it is unpacked to: JAX would also keep XLA's GPU autotuning
    results in the folder and write the folder's path into the compile options that every cache
    key hashes, so a cache moved or unpacked elsewhere would miss every program (measured on the
    CPU: 0 hits after a copy). The compiled programs themselves hold the autotuned choices, so
    that side cache is switched off.

    Must run before the first compilation of the process; returns the folder.
    """
    path = Path(directory)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError("compile_cache", f"{path}: cannot be made ({e.strerror or e})") from None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
    _reset_cache()
    return path


def _reset_cache() -> None:
    """JAX opens its cache once per process: a folder set after a first compilation (a Python
    session, a test) takes effect only once the opened cache is dropped."""
    try:
        from jax._src import compilation_cache

        compilation_cache.reset_cache()
    except (ImportError, AttributeError):  # another JAX: the setting applies from the next start
        pass


def cache_archive_name(card: str | None = None) -> str:
    """``xla-<card>.tar.xz``: the compile cache of one card kind (caches do not transfer)."""
    return f"xla-{card or card_name()}.tar.xz"


def count_cache_entries(directory: str | Path) -> int:
    """Files in a compile-cache folder (0 if it does not exist)."""
    d = Path(directory)
    return sum(1 for p in d.rglob("*") if p.is_file()) if d.is_dir() else 0


def pack_compile_cache(directory: str | Path, dest: str | Path, limit: int | None = None) -> Path:
    """Write the cache folder as one ``.tar.xz`` (atomically). An archive over ``limit`` bytes is
    not written (MjnavError naming its size), since it would not come back from the device."""
    directory, dest = Path(directory), Path(dest)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz", preset=1) as tar:
        for p in sorted(directory.rglob("*")):
            if p.is_file():
                tar.add(p, arcname=str(p.relative_to(directory)))
    data = buf.getvalue()
    if limit is not None and len(data) > limit:
        raise MjnavError(
            f"{dest}: the compile cache packs to {len(data) / 2**20:.1f} MiB, over the "
            f"{limit / 2**20:.0f} MiB that comes back from a device call; not written"
        )
    return atomic_write(dest, data)


def unpack_compile_cache(archive: str | Path, directory: str | Path) -> int:
    """Unpack a cache archive into ``directory``; returns the entries added. A damaged archive is
    reported (MjnavError naming it) and nothing of it is used."""
    archive, directory = Path(archive), Path(directory)
    try:
        with tarfile.open(archive, "r:xz") as tar:
            members = [m for m in tar.getmembers() if m.isfile()]
            for m in members:
                if m.name.startswith("/") or ".." in Path(m.name).parts:
                    raise MjnavError(f"{archive}: unsafe member {m.name!r}")
            tar.extractall(directory, members=members, filter="data")
    except (tarfile.TarError, OSError, EOFError) as e:
        raise MjnavError(f"{archive}: not a readable compile cache ({e})") from None
    return len(members)


# ----------------------------------------------------------------------------- compact state


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _versions() -> dict[str, str]:
    import importlib.metadata

    import flax

    try:
        version = importlib.metadata.version("mjnav")
    except importlib.metadata.PackageNotFoundError:  # a source tree on PYTHONPATH (the device)
        version = "source"
    return {"mjnav": version, "jax": jax.__version__, "flax": flax.__version__}


def compact_bytes(state: Any) -> tuple[bytes, bytes]:
    """``(state.msgpack, opt.msgpack)`` bytes of a :class:`~mjnav.learn.ppo.TrainState`: weights,
    normaliser, step count and RNG in their own dtypes; Adam's moments in bfloat16 (scalars such as
    an adaptive learning rate in their own)."""
    from flax import serialization

    host = jax.device_get(state)
    core = {
        "params": host.params,
        "normalizer_params": host.normalizer_params,
        "env_steps": host.env_steps,
        "rng": host.rng,
    }

    def half(x: Any) -> Any:
        # Scalars keep their dtype: with desired_kl the optimizer state holds the learning rate
        # and Adam's b1, b2, eps as scalars, and bfloat16 rounds b2 = 0.999 to 1.0.
        x = np.asarray(x)
        return x.astype(jnp.bfloat16) if np.issubdtype(x.dtype, np.floating) and x.ndim else x

    opt = jax.tree.map(half, host.optimizer_state)
    return serialization.to_bytes(core), serialization.to_bytes(opt)


def save_compact_state(
    directory: str | Path, run: str | Path, state: Any, update: int, config_digest: str
) -> dict[str, Any]:
    """Write the compact state of ``state`` (after ``update`` updates of the run folder ``run``) into
    ``directory``: the two weight files first, then ``run.tar.gz`` naming their digests, each
    atomically, so a copy cut off at any point is either the old state or refused. Returns the
    meta record (``state.json``)."""
    directory, run = Path(directory), Path(run)
    core, opt = compact_bytes(state)
    atomic_write(directory / STATE_FILE, core)
    atomic_write(directory / OPT_FILE, opt)
    meta = {
        "format": STATE_FORMAT,
        "update": int(update),
        "agent_steps": int(jax.device_get(state.env_steps)),
        "config_digest": config_digest,
        "sha256": {STATE_FILE: _digest(core), OPT_FILE: _digest(opt)},
        "versions": _versions(),
        "card": card_name(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in SMALL_RUN_FILES:
            if (run / name).is_file():
                tar.add(run / name, arcname=name)
        blob = json.dumps(meta, indent=1).encode()
        info = tarfile.TarInfo(STATE_META)
        info.size, info.mtime = len(blob), int(time.time())
        tar.addfile(info, io.BytesIO(blob))
    atomic_write(directory / RUN_ARCHIVE, buf.getvalue())
    return meta


def has_compact_state(directory: str | Path | None) -> bool:
    """Whether ``directory`` holds a compact state (its ``run.tar.gz``)."""
    return directory is not None and (Path(directory) / RUN_ARCHIVE).is_file()


def state_dir_problem(directory: str | Path, must_exist: bool = True) -> str | None:
    """What keeps ``directory`` from being a compact-state folder (``train --state DIR``), said
    in the user's terms; None where it is one (or, ``must_exist`` off, where it can become one)."""
    directory = Path(directory)
    made_by = "the folder `mjnav train --state DIR` writes"
    if directory.is_file():
        if directory.name.endswith((".tar.gz", ".tgz")):
            return (
                f"{directory}: a .tar.gz file, not a compact-state folder ({made_by}); a run "
                f"packed by `mjnav pack-run` is unpacked with `tar xzf {directory.name} -C DIR` "
                "and continued with `mjnav train --out DIR/<run> --resume`"
            )
        return f"{directory}: a file, not a compact-state folder ({made_by})"
    if not must_exist:
        return None
    if not directory.is_dir():
        return f"{directory}: no such folder (a compact state is {made_by})"
    if not (directory / RUN_ARCHIVE).is_file():
        return f"{directory}: no {RUN_ARCHIVE}, so not a compact state ({made_by})"
    return None


def check_state_dir(directory: str | Path, must_exist: bool = True) -> Path:
    """``directory`` as a compact-state folder, else MjnavError in :func:`state_dir_problem`'s
    words."""
    problem = state_dir_problem(directory, must_exist)
    if problem:
        raise MjnavError(problem)
    return Path(directory)


def read_compact_meta(directory: str | Path) -> dict[str, Any]:
    """``state.json`` of a compact state, checked against the two weight files' digests.

    Raises:
      MjnavError: not a state folder, or a file is missing, damaged or of another format (names
        the file and what is off).
    """
    directory = check_state_dir(directory)
    try:
        with tarfile.open(directory / RUN_ARCHIVE, "r:gz") as tar:
            member = tar.extractfile(STATE_META)
            meta = json.loads(member.read()) if member else None
    except (tarfile.TarError, OSError, KeyError, EOFError, json.JSONDecodeError) as e:
        raise MjnavError(f"{directory / RUN_ARCHIVE}: not a readable run state ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != STATE_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise MjnavError(
            f"{directory / RUN_ARCHIVE}: state format {got!r}, this mjnav reads {STATE_FORMAT}"
        )
    for name, want in meta["sha256"].items():
        f = directory / name
        if not f.is_file():
            raise MjnavError(f"{f}: missing (the state's {RUN_ARCHIVE} names it)")
        if _digest(f.read_bytes()) != want:
            raise MjnavError(
                f"{f}: does not match its digest in {RUN_ARCHIVE} (a copy cut off, or files of "
                "two different increments)"
            )
    return meta


def unpack_run_files(directory: str | Path, run: str | Path) -> list[str]:
    """Write the small run files of a compact state into the run folder ``run`` (made if needed),
    replacing the run's own; returns their names."""
    directory, run = Path(directory), Path(run)
    names = []
    with tarfile.open(directory / RUN_ARCHIVE, "r:gz") as tar:
        for m in tar.getmembers():
            if m.isfile() and m.name in SMALL_RUN_FILES:
                data = tar.extractfile(m)
                atomic_write(run / m.name, data.read() if data else b"")
                names.append(m.name)
    return names


def load_compact_state(
    directory: str | Path, target: Any, config_digest: str, meta: dict[str, Any] | None = None
) -> tuple[Any, int]:
    """``(state, update)``: the compact state in ``directory`` restored into the structure and
    dtypes of ``target`` (a fresh TrainState of this run's network). ``meta`` is its
    :func:`read_compact_meta` when the caller has read (and digest-checked) it already.

    Raises:
      MjnavError: damaged or foreign files, another run configuration, or weights of another
        network (each named, with what differs).
    """
    from flax import serialization

    directory = Path(directory)
    meta = meta or read_compact_meta(directory)
    if meta["config_digest"] != config_digest:
        raise MjnavError(
            f"{directory / RUN_ARCHIVE}: a state of another run configuration (digest "
            f"{meta['config_digest'][:12]}, this run {config_digest[:12]}); start from its policy "
            "with --init-from, or give the run's own settings"
        )
    core_t = {
        "params": target.params,
        "normalizer_params": target.normalizer_params,
        "env_steps": target.env_steps,
        "rng": target.rng,
    }
    try:
        core = serialization.from_bytes(core_t, (directory / STATE_FILE).read_bytes())
        opt = serialization.from_bytes(target.optimizer_state, (directory / OPT_FILE).read_bytes())
        # Back to the target's dtypes and shapes: a mismatch is another network, said here
        # rather than as a shape error inside the compiled update.
        like = like_array
        core = jax.tree.map(like, core_t, core)
        opt = jax.tree.map(like, target.optimizer_state, opt)
    except (ValueError, TypeError, KeyError) as e:
        raise MjnavError(
            f"{directory / STATE_FILE}: weights do not fit this run's network ({str(e)[:200]})"
        ) from None
    state = target.replace(
        params=core["params"],
        optimizer_state=opt,
        normalizer_params=core["normalizer_params"],
        env_steps=core["env_steps"],
        rng=core["rng"],
    )
    return state, int(meta["update"])


def like_array(ref: Any, x: Any) -> jax.Array:
    """``x`` as an array of ``ref``'s shape, dtype and weak type.

    The weak type matters: a restored scalar that lost it (the normaliser's ``std_eps``) makes the
    jitted update a different program, compiled again and cached apart from the fresh run's.

    Raises:
      ValueError: the shapes differ.
    """
    x = np.asarray(x)
    if tuple(np.shape(ref)) != x.shape:
        raise ValueError(f"shape {x.shape}, network wants {tuple(np.shape(ref))}")
    weak = isinstance(ref, int | float) or getattr(ref, "weak_type", False)
    dtype = jnp.asarray(ref).dtype
    out = jnp.asarray(x.astype(dtype) if x.dtype != dtype else x)
    if weak and out.ndim == 0:
        out = jnp.asarray(out.item())  # a Python scalar: weakly typed, as jit returns it
    return out


def config_digest(cfg: Any) -> str:
    """A digest of the run settings that a resume may not change (see ``config.RESUME_FREE``)."""
    from mjnav.learn.config import RESUME_FREE

    fields = {k: v for k, v in json.loads(cfg.to_json()).items() if k not in RESUME_FREE}
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def state_to_run(directory: str | Path, dest: str | Path) -> Path:
    """Make a run folder of a compact state, without building any world: its run files and
    ``params.msgpack`` (normaliser, policy, value), so ``mjnav eval``/``paper --policy``,
    ``ship-policy`` and ``--init-from`` read it like a finished run.

    Raises:
      MjnavError: the state is damaged or its weights do not fit its own network spec.
    """
    from flax import serialization

    from mjnav.learn import runs
    from mjnav.learn.networks import network_factory_from_spec

    directory, dest = Path(directory), Path(dest)
    meta = read_compact_meta(directory)
    unpack_run_files(directory, dest)
    spec = runs.load_spec(dest)
    template = runs.param_template(
        network_factory_from_spec(spec), runs.spec_observation_size(spec)
    )
    raw = serialization.msgpack_restore((directory / STATE_FILE).read_bytes())
    try:
        params = (
            serialization.from_state_dict(template[0], raw["normalizer_params"]),
            serialization.from_state_dict(template[1], raw["params"]["policy"]),
            serialization.from_state_dict(template[2], raw["params"]["value"]),
        )
    except (KeyError, ValueError, TypeError) as e:
        raise MjnavError(f"{directory / STATE_FILE}: does not fit its network.json ({e})") from None
    runs.save_params(dest, params)
    atomic_write(dest / STATE_META, json.dumps(meta, indent=1))
    return dest


def return_sizes(directory: str | Path) -> dict[str, int]:
    """Bytes of every file in ``directory`` (what a device call would bring back)."""
    return {p.name: p.stat().st_size for p in sorted(Path(directory).iterdir()) if p.is_file()}


def check_return_sizes(directory: str | Path) -> None:
    """Raise MjnavError if ``directory`` holds more than comes back from a device call."""
    sizes = return_sizes(directory)
    lim = RETURN_LIMITS
    big = [f"{k} {v / 2**20:.1f} MiB" for k, v in sizes.items() if v > lim["file_bytes"]]
    if len(sizes) > lim["files"] or big or sum(sizes.values()) > lim["total_bytes"]:
        raise MjnavError(
            f"{directory}: {len(sizes)} files, {sum(sizes.values()) / 2**20:.1f} MiB"
            f"{' (' + ', '.join(big) + ')' if big else ''}; a device call returns at most "
            f"{lim['files']} files of {lim['file_bytes'] / 2**20:.0f} MiB, "
            f"{lim['total_bytes'] / 2**20:.0f} MiB together"
        )


__all__ = [
    "OPT_FILE",
    "RETURN_LIMITS",
    "RUN_ARCHIVE",
    "STATE_FILE",
    "PhaseClock",
    "cache_archive_name",
    "card_name",
    "check_return_sizes",
    "check_state_dir",
    "compact_bytes",
    "config_digest",
    "count_cache_entries",
    "enable_compile_cache",
    "has_compact_state",
    "like_array",
    "load_compact_state",
    "pack_compile_cache",
    "process_start_time",
    "read_compact_meta",
    "return_sizes",
    "save_compact_state",
    "state_dir_problem",
    "state_to_run",
    "unpack_compile_cache",
    "unpack_run_files",
]
