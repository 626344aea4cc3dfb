"""Headless rendering: frames, MP4 files and world maps (skipped without a GL backend)."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from PIL import Image


def _gl() -> bool:
    from mjnav.eval.render import gl_available

    return gl_available()


needs_gl = pytest.mark.skipif(not _gl(), reason="no GL backend (EGL/OSMesa) can render here")


@pytest.fixture(scope="module")
def env(tiny_env):
    # The tiny room of test_evaluate (conftest): its reset and step are compiled once.
    return tiny_env


@needs_gl
def test_render_rollout_frames_and_mp4(tmp_path, env):
    import imageio_ffmpeg

    from mjnav.eval.policies import gap_follower
    from mjnav.eval.render import render_rollout

    out = tmp_path / "roll.mp4"
    lines: list[str] = []
    frames = render_rollout(
        env,
        gap_follower(env),
        jax.random.PRNGKey(0),
        6,
        out,
        width=160,
        height=128,
        show_lidar_of=0,
        astar_of=1,
        progress=lines.append,
    )
    assert len(frames) == 7
    # Progress as eval prints it (issue 24: render was silent for 48 s), then the encoding.
    assert (
        lines[0].startswith("render tiny, 2 agents: 1/6 frames") and "compile included" in lines[0]
    )
    assert "6/6 frames" in lines[-2] and lines[-1].endswith(f"encoding 7 frames into {out}")
    f = frames[-1]
    assert f.shape == (128, 160, 3) and f.dtype == np.uint8
    # Not blank: floor, walls, two robot colours, goals and overlays give many distinct colours,
    # dark walls and bright floor among them.
    colours = np.unique(f.reshape(-1, 3) // 32, axis=0)
    assert len(colours) > 10
    assert f.min() < 60 and f.max() > 180
    data = out.read_bytes()
    assert data[4:8] == b"ftyp"
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    n = sum(1 for _ in reader)
    assert tuple(meta["size"]) == (160, 128) and n == 7


@needs_gl
def test_render_rejects_bad_robot(env):
    from mjnav.errors import MjnavError
    from mjnav.eval.policies import gap_follower
    from mjnav.eval.render import render_rollout

    with pytest.raises(MjnavError, match="robot 5"):
        render_rollout(env, gap_follower(env), jax.random.PRNGKey(0), 2, None, show_lidar_of=5)


def test_show_world_png(tmp_path):
    from mjnav.eval.render import show_world

    out = show_world("swap", tmp_path / "swap.png", size=400)
    img = Image.open(out)
    assert img.size == (400, round(400 * 5 / 12))
    arr = np.asarray(img.convert("RGB"))
    assert len(np.unique(arr.reshape(-1, 3), axis=0)) > 5


def test_frame_size_follows_the_world_aspect():
    from mjnav.eval.render import frame_size
    from mjnav.worlds import get_world

    for name in ("tube", "swap", "hall", "multi"):
        w = get_world(name)
        fw, fh = frame_size(w)
        assert max(fw, fh) == 640 and fw % 2 == 0 and fh % 2 == 0
        assert fw / fh == pytest.approx(w.width / w.height, rel=0.02)
    w = get_world("tube")
    assert frame_size(w, 300, 200) == (300, 200)
    fw, fh = frame_size(w, height=100)
    assert fh == 100 and fw == 2 * round(100 * w.width / w.height / 2)


def test_gif_is_written_and_failures_leave_no_file(tmp_path):
    from mjnav.errors import MjnavError
    from mjnav.eval.render import check_video_path, write_video

    frames = [np.full((32, 48, 3), 40 * i, np.uint8) for i in range(5)]
    out = write_video(tmp_path / "v.gif", frames, fps=4.0)
    with Image.open(out) as img:
        assert img.format == "GIF" and img.n_frames == 5 and img.size == (48, 32)
    with pytest.raises(MjnavError, match="cannot write the video"):
        write_video(tmp_path / "empty.gif", [], fps=4.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.gif"]  # no 0-byte or partial file
    with pytest.raises(MjnavError, match="use one of .mp4, .gif"):
        check_video_path(tmp_path / "v.avi")
