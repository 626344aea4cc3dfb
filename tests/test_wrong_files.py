"""A file of the wrong kind is said as what it is and what to pass instead, in one line (issue 24
§4): an image for a world, an ONNX model for the numpy policy, a NaN goal for the robot example."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from mjnav.cli import main
from mjnav.errors import MjnavError
from mjnav.export import NumpyPolicy
from mjnav.files import describe_file
from mjnav.paths import MAPS_DIR

REPO = Path(__file__).resolve().parents[1]
PNG = REPO / "docs" / "replay.png"


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


def test_an_image_given_as_a_world_is_named_an_image(capsys, tmp_path):
    err = _err(capsys, ["show", str(PNG), "-o", str(tmp_path / "m.png")])
    assert f"{PNG}: is an image (PNG); pass the map's .yaml" in err
    pgm = MAPS_DIR / "example.pgm"
    err = _err(capsys, ["import-map", str(pgm), "-o", str(tmp_path / "w.yaml")])
    assert f"{pgm}: is an image (PGM); pass the map's .yaml" in err
    assert "codec" not in err and not list(tmp_path.iterdir())


def test_a_binary_world_file_is_said_binary(capsys, tmp_path):
    bad = tmp_path / "w.yaml"
    bad.write_bytes(b"\x00\xff\xfe binary")
    err = _err(capsys, ["show", str(bad), "-o", str(tmp_path / "m.png")])
    assert "is a binary file, not YAML/JSON text; expected a world file" in err
    assert "codec" not in err


@pytest.mark.parametrize(
    "head, name, kind",
    [
        (b"\x89PNG\r\n\x1a\n....", "a.png", "an image (PNG)"),
        (b"P5\n10 10\n255\n", "m.pgm", "an image (PGM)"),
        (b"PK\x03\x04....", "p.npz", "a zip archive (an exported .npz policy?)"),
        (b"\x08\x07\x12\x04", "p.onnx", "an ONNX model"),
        (b"image: m.pgm\n", "m.yaml", None),
    ],
)
def test_describe_file(tmp_path, head, name, kind):
    (tmp_path / name).write_bytes(head)
    assert describe_file(tmp_path / name) == kind


def test_an_onnx_file_for_the_numpy_policy_says_onnx_not_pickle(tmp_path):
    onnx = tmp_path / "policy.onnx"
    onnx.write_bytes(b"\x08\x07\x12\x07pytorch")
    with pytest.raises(MjnavError) as e:
        NumpyPolicy.load(onnx)
    msg = str(e.value)
    assert "is an ONNX model" in msg and "mjnav export-policy" in msg and "pickle" not in msg


def _example():
    spec = importlib.util.spec_from_file_location(
        "robot_step", REPO / "train/robot_step_example.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--goal", "nan", "1"], "--goal: expected a finite number, got 'nan'"),
        (["--vel", "0.3", "inf"], "--vel: expected a finite number, got 'inf'"),
        (["--half-width", "0"], "--half-width: expected a number > 0"),
    ],
)
def test_robot_example_refuses_non_finite_inputs(capsys, tmp_path, extra, says):
    with pytest.raises(SystemExit) as e:
        _example().main([str(tmp_path / "p.npz"), *extra])
    assert e.value.code == 2 and says in capsys.readouterr().err


def test_robot_example_given_an_onnx_file(capsys, tmp_path):
    onnx = tmp_path / "policy.onnx"
    onnx.write_bytes(b"\x08\x07\x12\x07pytorch")
    assert _example().main([str(onnx)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ONNX model" in err and "pickle" not in err
