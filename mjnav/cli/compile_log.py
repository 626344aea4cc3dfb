"""Where compile time goes: every XLA compilation of this process, one JSON line each, when the
environment variable ``MJNAV_COMPILE_LOG`` names a file.

A diagnostic for developers (docs/benchmarks.md, "The test suite's time"): ``pytest`` sets
``PYTEST_CURRENT_TEST`` while a test runs and the CLI processes a test starts inherit it, so each
line names the test that caused the compilation, in-process or not. The durations are JAX's own
(``/jax/core/compile/backend_compile_duration``): a program loaded from the persistent compile cache
shows its retrieval time, and ``cached`` says so. ``key`` is the end of the program's persistent
cache key where JAX computed one (a cache is set): two lines of one key compiled the same program
twice (a sharing the suite missed), two keys of one ``fun`` are different programs.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any

ENV = "MJNAV_COMPILE_LOG"
_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT = "/jax/compilation_cache/cache_retrieval_time_sec"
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
    key = _watch_cache_keys()

    def listen(event: str, duration: float, **kw: Any) -> None:
        if event == _CACHE_HIT:
            hit[0] = True
        elif event == _BACKEND_COMPILE:
            line = {
                "test": os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" (", 1)[0],
                "pid": os.getpid(),
                "fun": kw.get("fun_name", "?"),
                "s": round(duration, 3),
                "cached": hit[0],
                "key": key[0],
                "t": round(time.time(), 1),
            }
            hit[0], key[0] = False, None
            # One write per line (O_APPEND): processes that share the file do not interleave.
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps(line) + "\n")

    monitoring.register_event_duration_secs_listener(listen)
    _installed = True
    return True


def _watch_cache_keys() -> list[str | None]:
    """A one-item list that holds the persistent-cache key of the program being compiled (its
    last 16 characters), from JAX's own hit and miss loggers (wrapped; a JAX without them leaves
    it None)."""
    key: list[str | None] = [None]
    try:
        from jax._src import compiler
    except ImportError:
        return key
    for name in ("log_persistent_cache_hit", "log_persistent_cache_miss"):
        original = getattr(compiler, name, None)
        if original is None:
            continue

        def logged(module_name: str, cache_key: str, _original: Any = original) -> None:
            key[0] = str(cache_key)[-16:]
            _original(module_name, cache_key)

        setattr(compiler, name, logged)
    return key
