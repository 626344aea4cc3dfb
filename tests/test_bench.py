"""Tests of mjnav.eval.bench: result keys, finite positive rates, the report, the peer and its errors."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from mjnav.errors import ConfigError, MjnavError
from mjnav.eval.bench import format_report, run_bench
from mjnav.eval.stats import rounded
from mjnav.worlds.schema import world_from_dict

SIZES = dict(num_worlds=2, steps=3)
TIMING_KEYS = {
    "reset_s",
    "compile_s",
    "first_call_s",
    "times_s",
    "time_s",
    "ms_per_step",
    "world_steps_per_s",
    "agent_steps_per_s",
    "checksum",
    "checksum_finite",
}
SETUP_KEYS = {
    "world",
    "world_name",
    "num_worlds",
    "num_agents",
    "steps",
    "num_beams",
    "lidar_backend",
    "repeats",
    "seed",
    "device_kind",
    "platform",
    "jax_version",
    "jaxlib_version",
    "mujoco_version",
    "config",
}


@pytest.fixture(scope="module")
def world_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4 x 3 m room with one box and four nodes, saved as YAML."""
    world = world_from_dict(
        {
            "name": "benchbox",
            "arena": {"width": 4.0, "height": 3.0},
            "obstacles": [{"type": "box", "center": [2.0, 1.5], "size": [0.4, 0.4]}],
            "nodes": [[0.7, 0.7], [3.3, 0.7], [3.3, 2.3], [0.7, 2.3]],
            "agents": [2],
        }
    )
    path = tmp_path_factory.mktemp("worlds") / "benchbox.yaml"
    world.save(path)
    return path


@pytest.fixture(scope="module")
def result(world_file: Path) -> dict[str, Any]:
    return run_bench(str(world_file), None, num_beams=16, repeats=1, **SIZES)


def _check_timing(r: dict[str, Any], repeats: int = 1) -> None:
    assert TIMING_KEYS <= r.keys()
    assert len(r["times_s"]) == repeats
    for key in ("compile_s", "first_call_s", "time_s", "ms_per_step"):
        assert r[key] > 0 and math.isfinite(r[key]), key
    for key in ("world_steps_per_s", "agent_steps_per_s"):
        assert r[key] > 0 and math.isfinite(r[key]), key
    assert r["checksum_finite"]


def test_result_keys_and_rates(result: dict[str, Any]) -> None:
    assert SETUP_KEYS <= result.keys()
    assert result["num_agents"] == 2 and result["num_worlds"] == 2 and result["steps"] == 3
    assert result["world_name"] == "benchbox"
    assert result["config"]["lidar"]["num_beams"] == 16
    assert result["device_kind"]
    _check_timing(result)
    # The rates are consistent with each other.
    assert result["agent_steps_per_s"] == pytest.approx(2 * result["world_steps_per_s"])
    assert result["world_steps_per_s"] == pytest.approx(2 * 3 / result["time_s"])
    assert result["ms_per_step"] == pytest.approx(1e3 * result["time_s"] / 3)
    assert "peer" not in result and "physics_only" not in result


def test_format_report_ends_with_json(result: dict[str, Any]) -> None:
    text = format_report(result)
    lines = text.splitlines()
    assert len(lines) > 2
    assert "agent-steps/s" in text
    want = rounded(json.loads(json.dumps(result)), significant=6)
    assert json.loads(lines[-1]) == {"schema": "mjnav.bench/1", **want}  # docs/json.md


def test_format_report_json_has_no_float_noise(result: dict[str, Any]) -> None:
    # Issue 24: the bench JSON carried values like 19.999999999999996.
    noisy = {**result, "config": {**result["config"], "probe": 19.999999999999996}}
    noisy["time_s"] = 0.123456789123
    line = format_report(noisy).splitlines()[-1]
    assert '"probe": 20.0' in line and '"time_s": 0.123457' in line
    assert "99999999" not in line and "00000000" not in line


def test_bad_arguments(world_file: Path) -> None:
    with pytest.raises(ConfigError, match="peer"):
        run_bench(str(world_file), None, 1, 1, num_beams=16, peer="nope")
    with pytest.raises(ConfigError, match="steps"):
        run_bench(str(world_file), None, 1, 0, num_beams=16)


def test_missing_peer_package_is_a_clear_error(
    world_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A None entry in sys.modules makes the import fail, as if JaxMARL were not installed.
    for name in ("jaxmarl", "jaxmarl.environments", "jaxmarl.environments.jaxnav"):
        monkeypatch.setitem(sys.modules, name, None)
    from mjnav.eval.bench import PEER_INSTALL

    with pytest.raises(MjnavError, match="peer 'jaxnav' needs JaxMARL") as e:
        run_bench(str(world_file), None, 1, 1, num_beams=16, peer="jaxnav")
    assert str(e.value).endswith(PEER_INSTALL)


def test_peer_install_hint_is_the_readme_line() -> None:
    from mjnav.eval.bench import PEER_INSTALL

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"`{PEER_INSTALL}`" in readme


def test_too_many_worlds_are_refused_with_the_estimate(world_file: Path) -> None:
    """The batch's memory is estimated from the state's shapes (nothing allocated or compiled)."""
    from mjnav.eval.bench import STATE_COPIES, check_memory, state_bytes
    from mjnav.sim.env import make_env

    env = make_env(str(world_file), None, lidar__num_beams=16)
    per_world = state_bytes(env, 1)
    assert per_world > 0 and state_bytes(env, 10) == 10 * per_world
    need = check_memory(env, 100, free=10**15)
    assert need == STATE_COPIES * per_world * 100
    with pytest.raises(
        MjnavError, match=r"100 worlds need about .* GB .* use --num-worlds 1 or fewer"
    ):
        check_memory(env, 100, free=STATE_COPIES * per_world + 1, device="test GPU")
    with pytest.raises(MjnavError, match="worlds need about"):
        run_bench(str(world_file), None, 10**12, 1, num_beams=16)


@pytest.mark.slow  # measures both simulators (~40 s on a 2-core CPU)
def test_peer_jaxnav(world_file: Path) -> None:
    pytest.importorskip("jaxmarl")
    r = run_bench(str(world_file), None, num_beams=16, repeats=1, peer="jaxnav", **SIZES)
    peer = r["peer"]
    assert peer["name"] == "jaxnav"
    _check_timing(peer)
    assert peer["config"]["num_agents"] == 2
    assert peer["config"]["lidar_num_beams"] == 16
    assert peer["config"]["lidar_angle_factor"] == pytest.approx(0.75)
    assert peer["ratio"] == pytest.approx(r["agent_steps_per_s"] / peer["agent_steps_per_s"])
    text = format_report(r)
    assert "jaxnav" in text and json.loads(text.splitlines()[-1])["peer"]["name"] == "jaxnav"


@pytest.mark.slow
def test_train_bench_times_the_update_with_learning():
    from mjnav.eval.bench import format_train_report, run_train_bench
    from mjnav.learn.config import make_config

    cfg = make_config("smoke", out="")
    r = run_train_bench(cfg, updates=2)
    assert r["agent_steps_per_update"] == cfg.unroll_length * 64 and len(r["times_s"]) == 2
    assert r["agent_steps_per_s"] == pytest.approx(r["agent_steps_per_update"] / r["time_s"])
    assert r["compile_s"] > r["time_s"] > 0  # the first call compiles; it is not in the rate
    text = format_train_report(r)
    assert "agent-steps/s with learning" in text
    line = json.loads(text.splitlines()[-1])  # the JSON line: the result, rounded for people
    assert set(r) <= set(line)
    for k, v in r.items():
        if isinstance(v, float):
            assert line[k] == pytest.approx(v, rel=1e-3), k
        elif not isinstance(v, dict | list):
            assert line[k] == v, k
    with pytest.raises(ConfigError, match="updates"):
        run_train_bench(cfg, updates=0)


def test_bench_processes_script_reports_each_process(tmp_path):
    """train/bench_processes.py at a tiny budget: one process (the smoke trainer this file's
    first test compiles), every field of its report; bad input is one line. The 2- and 4-process
    runs are docs/benchmarks.md's (tests/test_distributed.py trains two processes)."""
    import subprocess

    script = Path(__file__).resolve().parents[1] / "train/bench_processes.py"
    out = tmp_path / "bp.json"
    argv = [sys.executable, str(script), "--processes", "1", "--updates", "1", "--repeats", "1"]
    run = subprocess.run([*argv, "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    (row,) = json.loads(out.read_text())
    assert row["processes"] == 1 and row["agents_here"] == row["agents"] == 64
    # The phases plus the launch (about 0 s here), each rounded to 10 ms.
    assert row["startup_s"] >= sum(row["phases_s"].values()) - 0.05 > 0
    assert row["agent_steps_per_s"] == pytest.approx(1024 / row["update_s"], rel=0.01)
    assert row["allreduce_s"] == 0 and row["collectives_s_per_update"] == 0  # nothing to reduce
    assert row["allreduces_per_update"] >= 1 and row["peak_rss_mib"] > 100
    assert "| 1 | 0 | 64 |" in run.stdout
    bad = subprocess.run([*argv, "--json", str(tmp_path / "x.txt")], capture_output=True, text=True)
    assert bad.returncode == 2 and "--json" in bad.stderr and "Traceback" not in bad.stderr
