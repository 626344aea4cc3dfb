"""Messages in the user's words: no internal names (``<options>``, ``<name>``, ``config out:``,
``show_lidar_of``), no object reprs from storage libraries, no reST markup in ``--help``, plurals
that agree with their count, and ``plot worlds``' usage as its check."""

from __future__ import annotations

import argparse
import logging
import re
import shutil
from pathlib import Path

import pytest

from mjnav.cli import main
from mjnav.cli.main import build_parser
from mjnav.errors import ConfigError, MjnavError, plural


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """The one error line of ``mjnav argv``, which must exit 2 without a traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


def test_plural() -> None:
    assert plural(1, "world") == "1 world" and plural(2, "world") == "2 worlds"
    assert plural(0, "box", "boxes") == "0 boxes" and plural(1, "box", "boxes") == "1 box"


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    p = build_parser()
    action = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


MARKUP = re.compile(r"``|:(class|func|mod|meth|data|attr|obj):|`")


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_help_has_no_rest_markup(command: str) -> None:
    text = _subparsers()[command].format_help()
    found = [ln.strip() for ln in text.splitlines() if MARKUP.search(ln)]
    assert not found, f"mjnav {command} --help: {found}"


def test_unknown_world_and_bad_map_options_name_no_internal_field(capsys, tmp_path) -> None:
    err = _err(capsys, ["show", "atlantis", "-o", str(tmp_path / "m.png")])
    assert "mjnav show: error: atlantis: unknown world (known: " in err and "<name>" not in err
    from mjnav.paths import MAPS_DIR

    err = _err(capsys, ["show", f"{MAPS_DIR / 'example.yaml'}@agents=0", "-o", str(tmp_path / "m")])
    assert "@agents=0: agents: expected an integer >= 1, got '0'" in err and "<options>" not in err


def test_path_config_errors_are_shown_without_config_out(capsys, tmp_path) -> None:
    assert str(ConfigError("out", "runs/x: already holds a run")) == "runs/x: already holds a run"
    assert str(ConfigError("ppo.lr", "must be > 0")) == "config ppo.lr: must be > 0"
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "keep").write_text("x")
    from mjnav.paths import DEFAULT_POLICY

    err = _err(capsys, ["ship-policy", str(DEFAULT_POLICY), "-o", str(dest)])
    assert f"mjnav ship-policy: error: {dest}: already holds files" in err
    assert "config out" not in err


def test_render_robot_options_speak_of_the_options(capsys, tmp_path) -> None:
    out = tmp_path / "v.mp4"
    err = _err(capsys, ["render", "--world", "tube", "--lidar", "5", "-o", str(out)])
    assert "--lidar 5: no such robot; the world has 2 robots (robots 0 to 1)" in err
    assert "show_lidar_of" not in err
    err = _err(capsys, ["render", "--world", "tube", "--astar", "2", "-o", str(out)])
    assert "--astar 2: no such robot" in err and "astar_of" not in err


def test_plot_worlds_usage_matches_its_check(capsys, tmp_path) -> None:
    usage = _subparsers()["plot"].format_usage()
    assert "{algos,worlds} RUN [RUN ...]" in usage
    assert "one for worlds" in " ".join(_subparsers()["plot"].format_help().split())
    err = _err(capsys, ["plot", "worlds", "a", "b", "-o", str(tmp_path / "p.png")])
    assert "plot worlds takes one run directory, got 2" in err


def test_world_messages_agree_with_the_count() -> None:
    import dataclasses

    from mjnav.errors import WorldError
    from mjnav.worlds import get_world

    tube = get_world("tube")
    with pytest.raises(WorldError) as info:
        dataclasses.replace(tube, nodes=tube.nodes[:1]).validate_for(1, 0.176)
    assert "too few nodes for 1 agent: at least 2 are needed" in info.value.message
    assert "1 agents" not in str(info.value)


def test_damaged_checkpoint_message_has_no_object_repr(tmp_path: Path) -> None:
    import jax.numpy as jnp
    import orbax.checkpoint as ocp

    from mjnav.learn import runs

    logging.getLogger("absl").setLevel(logging.CRITICAL)
    out = tmp_path / "run"
    target = {"w": jnp.arange(1000.0), "b": jnp.ones(3)}
    manager = runs.checkpoint_manager(out / "checkpoints")
    for step in (1, 2):
        manager.save(step, args=ocp.args.StandardSave(target))
        manager.wait_until_finished()
    manager.close()

    def damage(
        step: int,
    ) -> None:  # the array data of one checkpoint cut in half (a kill, a full disk)
        for f in (out / "checkpoints" / str(step) / "default").glob("ocdbt.process_*/d/*"):
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])

    damage(2)
    logs: list[str] = []
    _, step = runs.restore_latest_intact(out, target, log=logs.append)
    assert step == 1
    line = next(s for s in logs if "damaged checkpoint" in s)
    assert f"{out / 'checkpoints' / '2'}: damaged checkpoint (" in line
    assert "<bound method" not in line and "pybind11" not in line and "TensorStore(" not in line
    # TensorStore's own cause (what is wrong with which file) is what is kept.
    assert "OCDBT database" in line or "DATA_LOSS" in line or "OUT_OF_RANGE" in line, line
    shutil.rmtree(out / "damaged")
    damage(1)
    with pytest.raises(MjnavError) as info:
        runs.restore_latest_intact(out, target, log=logs.append)
    assert "cannot restore" in str(info.value) and "<bound method" not in str(info.value)
