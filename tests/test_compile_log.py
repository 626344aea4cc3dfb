"""``MJNAV_COMPILE_LOG``: one JSON line per XLA compilation, naming the test that caused it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SCRIPT = """
from mjnav.cli import compile_log
assert compile_log.install_from_env() and compile_log.install_from_env()  # once, then a no-op
import time
import jax
jax.jit(lambda x: x * 2.0 + 1.0)(3.0).block_until_ready()
jax.jit(lambda x: x * 2.0 + 1.0)(3.0).block_until_ready()  # a second trace of the same program
# The same program under another compile option: another key, the same program hash.
jax.jit(lambda x: x * 2.0 + 1.0).lower(3.0).compile({"xla_cpu_enable_fast_math": False})

def slow_to_trace(x):
    time.sleep(0.05)  # Python work while tracing: the trace line shows it
    return x + 1.0

jax.jit(slow_to_trace)(1.0).block_until_ready()
"""


def test_every_compilation_is_a_line_with_its_test(tmp_path):
    log = tmp_path / "compiles.jsonl"
    env = dict(os.environ, MJNAV_COMPILE_LOG=str(log), PYTEST_CURRENT_TEST="t.py::test_x (call)")
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path / "cache")
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    subprocess.run([sys.executable, "-c", SCRIPT], env=env, check=True, timeout=120)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    compiles = [x for x in lines if x["stage"] == "compile"]
    mine = [x for x in compiles if x["fun"] == "jit(<lambda>)"]
    assert len(mine) == 3, lines
    mine, optioned = mine[:2], mine[2]
    assert all(x["test"] == "t.py::test_x" and x["pid"] > 0 and x["s"] >= 0 for x in mine)
    # The second program is the first one again: the persistent cache serves it, and says so.
    assert [x["cached"] for x in mine] == [False, True]
    # One program, one key (the end of JAX's cache key); another program has another.
    assert mine[0]["key"] and mine[0]["key"] == mine[1]["key"]
    assert all(x["key"] != mine[0]["key"] for x in compiles if x["fun"] != "jit(<lambda>)")
    # The program's own hash tells one program under two keys from two programs.
    assert mine[0]["ir"] and mine[0]["ir"] == mine[1]["ir"] == optioned["ir"]
    assert optioned["key"] != mine[0]["key"] and not optioned["cached"]
    assert all(x["ir"] != mine[0]["ir"] for x in compiles if x["fun"] != "jit(<lambda>)")
    # Tracing, which runs before any compilation, cached or not, has lines of its own.
    traced = [x for x in lines if x["stage"] == "trace" and x["fun"] == "slow_to_trace"]
    assert len(traced) == 1 and traced[0]["s"] >= 0.05, lines
    assert {x["stage"] for x in lines} == {"trace", "lower", "compile"}


def test_nothing_is_registered_without_the_variable(monkeypatch):
    from mjnav.cli import compile_log

    monkeypatch.delenv(compile_log.ENV, raising=False)
    monkeypatch.setattr(compile_log, "_installed", False)
    assert compile_log.install_from_env() is False
