"""Where compile time goes: every XLA compilation of this process, one JSON line each, when the
environment variable ``MJNAV_COMPILE_LOG`` names a file.

A diagnostic for developers (docs/benchmarks.md, "The test suite's time"): ``pytest`` sets
``PYTEST_CURRENT_TEST`` while a test runs and the CLI processes a test starts inherit it, so each
line names the test that caused the compilation, in-process or not. The durations are JAX's own
(``/jax/core/compile/backend_compile_duration``): a program loaded from the persistent compile cache
shows its retrieval time, and ``cached`` says so. ``key`` is the end of the program's persistent
cache key where JAX computed one (a cache is set): two lines of one key compiled the same program
twice (a sharing the suite missed). ``ir`` hashes the program itself (its canonical IR, without
source locations): two keys of one ``ir`` are one program under other compile options (another
cache folder, say), two ``ir`` are different programs.

Tracing a function to a jaxpr and lowering it to an MLIR module run in Python before every
compilation, cached or not, and the compile cache cannot skip them: they are logged as lines of
``"stage": "trace"`` and ``"stage": "lower"`` (the compilations carry ``"stage": "compile"``).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from typing import Any

ENV = "MJNAV_COMPILE_LOG"
_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT = "/jax/compilation_cache/cache_retrieval_time_sec"
_STAGES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
}
_installed = False


def install_from_env() -> bool:
    """Register the listener when ``MJNAV_COMPILE_LOG`` is set (once per process); True if it is."""
    global _installed
    path = os.environ.get(ENV)
    if not path or _installed:
        return _installed
    from jax import monitoring

    # JAX reports a cache hit just before the backend-compile event of the same program.
    hit = [False]
    key, ir = _watch_cache_keys()

    def write(stage: str, duration: float, fun: str, **extra: Any) -> None:
        line = {
            "test": os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" (", 1)[0],
            "pid": os.getpid(),
            "stage": stage,
            "fun": fun,
            "s": round(duration, 3),
            **extra,
            "t": round(time.time(), 1),
        }
        # One write per line (O_APPEND): processes that share the file do not interleave.
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")

    def listen(event: str, duration: float, **kw: Any) -> None:
        if event == _CACHE_HIT:
            hit[0] = True
        elif event == _BACKEND_COMPILE:
            write("compile", duration, kw.get("fun_name", "?"), cached=hit[0], key=key[0], ir=ir[0])
            hit[0], key[0], ir[0] = False, None, None
        elif event in _STAGES and duration >= 0.01:  # the many tiny ones would swamp the file
            write(_STAGES[event], duration, kw.get("fun_name", "?"))

    monitoring.register_event_duration_secs_listener(listen)
    _installed = True
    return True


def _watch_cache_keys() -> tuple[list[str | None], list[str | None]]:
    """Two one-item lists that hold, for the program whose persistent-cache key JAX computes
    (from a wrapped ``cache_key.get``), the key's last 16 characters and a hash of the program's
    canonical IR (JAX's own canonical form: debug information stripped); None with a JAX that
    lacks them."""
    key: list[str | None] = [None]
    ir: list[str | None] = [None]
    try:
        from jax._src import cache_key
    except ImportError:
        return key, ir
    original = getattr(cache_key, "get", None)
    canonical = getattr(cache_key, "_canonicalize_ir", None)
    if original is None:
        return key, ir

    def get(module: Any, *args: Any, **kw: Any) -> str:
        result = original(module, *args, **kw)
        key[0] = str(result)[-16:]
        try:
            text = canonical(module, cache_key.IgnoreCallbacks.NO)
            ir[0] = hashlib.sha256(text).hexdigest()[:16]
        except Exception:  # a diagnostic must never break a compilation
            ir[0] = None
        return result

    cache_key.get = get
    return key, ir
