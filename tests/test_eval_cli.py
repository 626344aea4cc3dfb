"""Evaluation commands refuse bad input before any work: typos of a policy name, output paths that
cannot be written, video suffixes, a bad MUJOCO_GL, a policy made for another observation. Every case
is checked in-process (or in one cheap subprocess) and fails before anything compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjnav.cli import main


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """stderr of ``mjnav argv``, which must exit 2 without a traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_policy_typo_suggests_the_builtin_name(capsys):
    err = _err(capsys, ["eval", "--policy", "scriptd", "--world", "tube"])
    assert "did you mean 'scripted'" in err
    err = _err(capsys, ["demo", "--policy", "randm", "--out", ""])
    assert "did you mean 'random'" in err


@pytest.mark.parametrize("where", ["proc", "under_file"])
def test_eval_json_path_is_checked_before_the_evaluation(capsys, tmp_path, where):
    afile = tmp_path / "a_file"
    afile.write_text("keep")
    target = "/proc/x.json" if where == "proc" else str(afile / "x.json")
    if where == "proc" and not Path("/proc").is_dir():
        pytest.skip("no /proc")
    err = _err(capsys, ["eval", "--policy", "scripted", "--world", "tube", "--json", target])
    assert "--json" in err and ("cannot write" in err or "is a file" in err)
    assert afile.read_text() == "keep"


def test_demo_out_under_a_file_is_refused_first(capsys, tmp_path):
    afile = tmp_path / "a_file"
    afile.write_text("keep")
    err = _err(capsys, ["demo", "--world", "tube", "--out", str(afile / "demo")])
    assert "is a file" in err and afile.read_text() == "keep"


def test_export_policy_output_checks(capsys, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    existing = tmp_path / "policy.npz"
    existing.write_bytes(b"shipped")
    err = _err(capsys, ["export-policy", str(run), "-o", str(existing)])
    assert "exists; pass --force" in err and existing.read_bytes() == b"shipped"
    afile = tmp_path / "a_file"
    afile.write_text("x")
    err = _err(capsys, ["export-policy", str(run), "-o", str(afile / "p.npz")])
    assert "is a file" in err
    if Path("/proc").is_dir():
        assert "cannot write" in _err(capsys, ["export-policy", str(run), "-o", "/proc/x.npz"])
    # With --force the output passes its check and the (empty) run directory is what fails.
    err = _err(capsys, ["export-policy", str(run), "-o", str(existing), "--force"])
    assert "config.json" in err and existing.read_bytes() == b"shipped"


def test_render_refuses_a_suffix_it_cannot_write(capsys, tmp_path):
    out = tmp_path / "x.avi"
    err = _err(capsys, ["render", "--world", "tube", "-o", str(out)])
    assert ".mp4" in err and ".gif" in err and not out.exists()
    afile = tmp_path / "a_file"
    afile.write_text("x")
    assert "is a file" in _err(capsys, ["render", "-o", str(afile / "v.mp4")])


def test_bogus_mujoco_gl_is_a_clear_error(tmp_path):
    env = dict(os.environ, MUJOCO_GL="bogus")
    p = subprocess.run(
        [sys.executable, "-m", "mjnav", "render", "-o", str(tmp_path / "v.mp4")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 2, p.stderr
    assert "MUJOCO_GL" in p.stderr and "egl" in p.stderr and "osmesa" in p.stderr
    assert "glfw" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "v.mp4").exists()


def test_gl_env_error_accepts_what_mujoco_accepts():
    from mjnav.eval.render import gl_env_error

    for ok in ({}, {"MUJOCO_GL": "egl"}, {"MUJOCO_GL": " OSMesa "}, {"MUJOCO_GL": "glfw"}):
        assert gl_env_error(ok) is None
    assert "MUJOCO_GL='bogus'" in gl_env_error({"MUJOCO_GL": "bogus"})


def _fake_run(path: Path, beams: int, frames: int = 4) -> Path:
    """A run directory with untrained params (no training)."""
    from mjnav.learn.config import TrainConfig
    from mjnav.learn.networks import network_factory_from_spec
    from mjnav.learn.runs import param_template, save_run

    spec = {"name": "mjnav.lidar_ppo", "version": 1, "num_beams": beams, "frames": frames}
    spec.update(
        action_space="continuous",
        num_discrete=10,
        std_type="param",
        init_noise_std=1.0,
        min_std=0.001,
        kernel_init="orthogonal",
        obs_key="state",
    )
    params = param_template(network_factory_from_spec(spec), frames * (beams + 5))
    save_run(path, TrainConfig(num_beams=beams), params, spec, [])
    return path


def test_mismatched_policy_is_refused_and_nothing_is_overwritten(capsys, tmp_path):
    run = _fake_run(tmp_path / "run24", 24)
    out = tmp_path / "result.json"
    out.write_text('{"kept": true}')
    argv = ["eval", "--policy", str(run), "--world", "tube", "--beams", "16", "--json", str(out)]
    err = _err(capsys, [*argv, "--force"])  # past the output check, to the policy's
    assert "24 lidar beams" in err and "16" in err
    assert json.loads(out.read_text()) == {"kept": True}


def test_policy_with_other_frame_count_is_refused(tmp_path):
    from mjnav.errors import MjnavError
    from mjnav.eval.evaluate import check_policy_spec
    from mjnav.sim.env import make_env

    env = make_env("tube", 2, lidar__num_beams=16)
    spec = {"num_beams": 16, "frames": 2, "action_space": "continuous"}
    with pytest.raises(MjnavError, match="2 stacked frames.*stacks 4"):
        check_policy_spec("run", spec, env)
    with pytest.raises(MjnavError, match="action space discrete"):
        check_policy_spec("run", dict(spec, frames=4, action_space="discrete"), env)
