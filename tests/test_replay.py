"""``mjnav replay``: the data encoding round trip, the recording against the rollout it records, the
page in a real (headless) Chromium, and bad input refused like ``mjnav eval`` refuses it."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL_BEAMS

from mjnav.cli import main
from mjnav.eval import replay as rp

STEPS = 60
WORLDS = 2

# --------------------------------------------------------------------------------------------------
# Encoding


def _synthetic(F: int = 7, W: int = 2, A: int = 3, B: int = 5, rays: bool = True) -> rp.Replay:
    """A replay of random numbers in the ranges a rollout produces, one agent parked for a while."""
    g = np.random.default_rng(0)
    pose = np.concatenate(
        [g.uniform(0, 12, (F, W, A, 2)), g.uniform(-np.pi, np.pi, (F, W, A, 1))], -1
    )
    pose[2:4, 1, 2] = np.nan  # parked
    obs = np.stack(
        [
            g.uniform(-np.pi, np.pi, (F, W, A)),
            g.uniform(0, 15, (F, W, A)),
            g.uniform(0, 0.6, (F, W, A)),
            g.uniform(-1.5, 1.5, (F, W, A)),
        ],
        -1,
    )
    n = 4
    episodes = {
        "world": np.array([0, 0, 1, 1], np.int32),
        "agent": np.array([0, 0, 2, 1], np.int32),
        "start_frame": np.array([0, 3, 0, 0], np.int32),
        "end_frame": np.array([3, 6, 6, 6], np.int32),
        "outcome": np.array([1, 0, 3, 4], np.int32),
        "start": g.uniform(0, 12, (n, 2)),
        "goal": g.uniform(0, 12, (n, 2)),
        "end": g.uniform(0, 12, (n, 2)),
        "duration": np.array([0.75, 0.75, 1.5, 1.5]),
        "travelled": g.uniform(0, 3, n),
        "shortest": np.array([2.0, np.inf, 1.0, np.nan]),
        "path": np.array([0, -1, 1, 1], np.int32),
    }
    world = {
        "name": "synthetic <world>",  # the '<' must not end the page's script element
        "width": 12.0,
        "height": 5.0,
        "boxes": [[6.0, 2.5, 0.5, 1.0, 0.3]],
        "circles": [[2.0, 2.0, 0.4]],
        "pairing": "random",
        "starts": [[1.0, 1.0], [11.0, 4.0]],
        "goals": [],
        "start_group": [0, 0],
        "goal_group": [],
    }
    meta = {
        "format": rp.REPLAY_FORMAT,
        "world": world["name"],
        "policy": "scripted",
        "num_agents": A,
        "num_worlds": W,
        "steps": F - 1,
        "ctrl_dt": 0.25,
        "max_steps": 500,
        "robot_radius": 0.176,
        "goal_tolerance": 0.3,
        "range_max": 20.0,
        "rays_world": 1 if rays else None,
        "rays_robot": 2 if rays else None,
        "seed": 3,
        "counts": {"goal": 1, "collision_world": 0, "collision_robot": 1, "timeout": 1},
    }
    return rp.Replay(
        meta=meta,
        world=world,
        colors=g.uniform(0, 1, (A, 3)),
        pose=pose,
        obs=obs,
        beams=np.linspace(-2.35, 2.35, B),
        rays=g.uniform(0.06, 20.0, (F, B)) if rays else None,
        episodes=episodes,
        paths=[g.uniform(0, 12, (5, 2)), g.uniform(0, 12, (2, 2))],
    )


def _assert_close(a: rp.Replay, b: rp.Replay) -> None:
    """``b`` is ``a`` up to the encoding's quantization."""
    assert b.meta == a.meta and b.world == a.world
    np.testing.assert_allclose(b.colors, a.colors, atol=1e-4)
    nan = np.isnan(a.pose[..., 0])
    np.testing.assert_array_equal(np.isnan(b.pose[..., 0]), nan)
    np.testing.assert_allclose(b.pose[~nan][:, :2], a.pose[~nan][:, :2], atol=rp.POS_UNIT / 2)
    dyaw = (b.pose[~nan][:, 2] - a.pose[~nan][:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(dyaw).max() <= np.pi / rp.ANGLE_SCALE
    dbear = (b.obs[..., 0] - a.obs[..., 0] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(dbear).max() <= np.pi / rp.ANGLE_SCALE
    np.testing.assert_allclose(b.obs[..., 1], a.obs[..., 1], atol=0.005 + 1e-9)
    np.testing.assert_allclose(b.obs[..., 2:], a.obs[..., 2:], atol=0.0005 + 1e-9)
    np.testing.assert_allclose(b.beams, a.beams, atol=1e-6)
    if a.rays is None:
        assert b.rays is None
    else:
        np.testing.assert_allclose(b.rays, a.rays, atol=0.005 + 1e-9)
    for k in ("world", "agent", "start_frame", "end_frame", "outcome", "path"):
        np.testing.assert_array_equal(b.episodes[k], a.episodes[k])
    for k in ("start", "goal", "end"):
        np.testing.assert_allclose(b.episodes[k], a.episodes[k], atol=rp.POS_UNIT / 2)
    for k in ("duration", "travelled"):
        np.testing.assert_allclose(b.episodes[k], a.episodes[k], atol=5e-4)
    sa, sb = a.episodes["shortest"], b.episodes["shortest"]
    fin = np.isfinite(sa)
    np.testing.assert_array_equal(np.isfinite(sb), fin)  # inf and NaN both read back as unknown
    np.testing.assert_allclose(sb[fin], sa[fin], atol=5e-4)
    assert len(b.paths) == len(a.paths)
    for pa, pb in zip(a.paths, b.paths, strict=True):
        np.testing.assert_allclose(pb, pa, atol=rp.POS_UNIT / 2)


@pytest.mark.parametrize("rays", [True, False])
def test_encoding_round_trip(tmp_path: Path, rays: bool):
    a = _synthetic(rays=rays)
    doc = rp.encode_replay(a)
    json.dumps(doc, allow_nan=False)  # plain JSON, no NaN or inf
    _assert_close(a, rp.decode_replay(doc))
    # Through the page: the document survives the <script> element and reads back the same.
    page = rp.write_replay(tmp_path / "r.html", a)
    assert page.read_text().count("</script>") == 2
    b = rp.read_replay(page)
    _assert_close(a, b)
    # Decoding is exact on quantized values: a second round trip changes nothing.
    c = rp.decode_replay(rp.encode_replay(b))
    np.testing.assert_array_equal(np.isnan(c.pose), np.isnan(b.pose))
    np.testing.assert_allclose(c.pose[~np.isnan(c.pose)], b.pose[~np.isnan(b.pose)], atol=1e-12)


def test_encoding_rejects_another_format():
    doc = rp.encode_replay(_synthetic())
    doc["meta"]["format"] = "something/9"
    with pytest.raises(rp.MjnavError, match="format"):
        rp.decode_replay(doc)


def test_size_of_the_issue_example_is_under_5_mb():
    # 16 robots x 500 steps x 8 worlds, one robot's 1081-beam scans: the encoding's size does not
    # depend on the values, only on the shapes and the episode count (~1000 episodes here).
    r = _synthetic(F=501, W=8, A=16, B=1081)
    n = 1000
    g = np.random.default_rng(1)
    r.episodes = {
        k: (np.resize(v, (n, 2)) if v.ndim == 2 else np.resize(v, n)) for k, v in r.episodes.items()
    }
    r.paths = [g.uniform(0, 12, (12, 2)) for _ in range(240)]
    size = len(rp.replay_html(r).encode())
    assert size < 5e6, size


def test_page_size_estimate_and_the_steps_that_fit():
    r = _synthetic(F=501, W=8, A=16, B=1081)
    real = len(rp.replay_html(r).encode())
    assert abs(rp.page_bytes(8, 16, 500, 1081) - real) < 0.02 * real
    fit = rp.steps_that_fit(8, 16, 1081)
    assert rp.page_bytes(8, 16, fit, 1081) <= rp.PAGE_BUDGET_BYTES
    assert rp.page_bytes(8, 16, fit + 1, 1081) > rp.PAGE_BUDGET_BYTES
    assert rp.page_size_note(8, 16, 500, 1081) is None
    note = rp.page_size_note(8, 16, 2000, 1081)
    assert note is not None and f"--steps {fit} fits" in note and "10.6 MB" in note
    assert "--no-rays" not in rp.page_size_note(8, 16, 4000, None)
    # Exactly the steps asked for, in chunks of at most 100 where a divisor allows.
    assert [rp.replay_chunk(n) for n in (60, 500, 300, 730, 499)] == [60, 100, 100, 73, 499]


def test_replay_says_the_page_is_too_large_before_recording(capsys, tmp_path, monkeypatch):
    # Issue 24: `replay --steps` past what fits the page says so before the rollout.
    def stop(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "record_replay", stop)
    argv = ["replay", "--policy", "scripted", "--world", "tube", "--beams", "8"]
    argv += ["--steps", "20000", "-o", str(tmp_path / "big.html")]
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "note: 20000 steps of 8 worlds x 2 robots make a page of about" in err
    assert "fits" in err and not (tmp_path / "big.html").exists()


def test_template_is_package_data():
    # The wheel must carry the page template (pyproject's package-data), read through importlib.
    import tomllib
    from fnmatch import fnmatch

    assert rp.PLACEHOLDER in rp.template()
    patterns = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["tool"][
        "setuptools"
    ]["package-data"]["mjnav"]
    assert any(fnmatch(f"eval/{rp.TEMPLATE}", p) for p in patterns), patterns


# --------------------------------------------------------------------------------------------------
# A recorded rollout


# The progress lines of the `recorded` fixture's recording.
RECORD_LINES: list[str] = []


@pytest.fixture(scope="module")
def recorded(small_env):
    import jax

    from mjnav.eval.policies import gap_follower

    result, replay = rp.record_replay(
        small_env,
        gap_follower(small_env),
        jax.random.PRNGKey(1),
        WORLDS,
        STEPS,
        rays=(0, 1),
        policy_name="scripted",
        progress=RECORD_LINES.append,
    )
    return small_env, result, replay


def test_recording_prints_progress(recorded):
    # Issue 24: replay was silent for 53 s; it prints progress lines as eval does.
    env, result, _ = recorded
    assert RECORD_LINES[0].startswith(f"{env.world.name}, ")
    assert f"{STEPS}/{STEPS} steps" in RECORD_LINES[0] and "compile included" in RECORD_LINES[0]
    assert RECORD_LINES[-1] == f"building the page: {result.episodes} finished agent-episodes"


def test_replay_is_the_rollout(recorded):
    env, result, replay = recorded
    tr = result.trace
    A = env.num_agents
    assert replay.pose.shape == (STEPS + 1, WORLDS, A, 3)
    assert tr["pose"].shape == replay.pose.shape and replay.rays.shape == (STEPS + 1, SMALL_BEAMS)
    ok = ~np.asarray(tr["parked"])
    np.testing.assert_allclose(replay.pose[ok], np.asarray(tr["pose"])[ok], atol=1e-5)
    ep = replay.episodes
    done = ep["outcome"] > 0
    assert result.episodes > 0, "the scripted robots should finish some episodes in 60 steps"
    # Every finished episode of the rollout is a row, with its outcome, duration and length.
    assert done.sum() == result.episodes
    assert sorted(ep["outcome"][done]) == sorted(result.outcome)
    np.testing.assert_allclose(sorted(ep["duration"][done]), sorted(result.duration))
    np.testing.assert_allclose(sorted(ep["travelled"][done]), sorted(result.travelled))
    # Rows tile each agent's timeline: an episode starts where the previous one ended.
    for w in range(WORLDS):
        for a in range(A):
            rows = np.nonzero((ep["world"] == w) & (ep["agent"] == a))[0]
            assert ep["start_frame"][rows[0]] == 0
            assert (ep["start_frame"][rows[1:]] == ep["end_frame"][rows[:-1]]).all()
            assert ep["outcome"][rows[-1]] == 0 and ep["end_frame"][rows[-1]] == STEPS
    # A finished episode's duration is its frames, and it ends where the trace says it did.
    for e in np.nonzero(done)[0]:
        w, a, t = ep["world"][e], ep["agent"][e], ep["end_frame"][e]
        assert ep["duration"][e] == pytest.approx((t - ep["start_frame"][e]) * env.config.ctrl_dt)
        assert tr["outcome"][t, w, a] == ep["outcome"][e]
        np.testing.assert_allclose(ep["end"][e], tr["end_xy"][t, w, a], atol=1e-5)
    # The reference path of each episode runs from its start to its goal, no shorter than the
    # straight line, and is the path the rollout's shortest measures (less the goal tolerance).
    from mjnav.worlds.grid import path_length

    for e in range(len(ep["outcome"])):
        k = ep["path"][e]
        assert k >= 0
        p = replay.paths[k]
        np.testing.assert_allclose(p[0], ep["start"][e], atol=1e-9)
        np.testing.assert_allclose(p[-1], ep["goal"][e], atol=1e-9)
        assert path_length(p) >= np.linalg.norm(p[-1] - p[0]) - 1e-9
        tol = env.config.goal_tolerance
        assert max(path_length(p) - tol, 0) == pytest.approx(ep["shortest"][e], abs=1e-6)


# --------------------------------------------------------------------------------------------------
# The page in a real browser

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--force-device-scale-factor=1",
    "--hide-scrollbars",
    "--enable-logging=stderr",
    "--v=0",
]
WINDOW = (1000, 640)
VIEW = (600, 420)  # the page's size=WxH: a fixed view, the same in --dump-dom and --screenshot runs


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip(
        "chromium not installed (Debian: apt-get install chromium; `make sysdeps` installs it "
        "when run as root)"
    )


def _browse(
    page: Path,
    hash_: str,
    tmp: Path,
    *,
    screenshot: Path | None = None,
    virtual_ms: int | None = None,
) -> tuple[str, str]:
    """(stdout, console lines) of one headless Chromium visit of ``page#hash_``; the DOM after
    ``virtual_ms`` of virtual time (timers run, no waiting) when given."""
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    out = ["--screenshot=" + str(screenshot)] if screenshot else ["--dump-dom"]
    if virtual_ms is not None:
        out.append(f"--virtual-time-budget={virtual_ms}")
    p = subprocess.run(
        [
            _chromium(),
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={WINDOW[0]},{WINDOW[1]}",
            *out,
            page.resolve().as_uri() + "#" + hash_,
        ],
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    console = "\n".join(line for line in p.stderr.splitlines() if ":CONSOLE" in line)
    return p.stdout, console


def _only_ready(console: str) -> None:
    """The page logged its one ready line and nothing else (no error, no warning)."""
    lines = [line for line in console.splitlines() if line.strip()]
    assert len(lines) == 1 and "mjnav replay ready" in lines[0], console


def _body(dom: str) -> dict[str, str]:
    """The data attributes of the page's <body> (frame, world, robot, view)."""
    body = re.search(r"<body([^>]*)>", dom).group(1)
    return {k: html.unescape(v) for k, v in re.findall(r'data-([a-z]+)="([^"]*)"', body)}


def _disc_fraction(img: np.ndarray, cx: float, cy: float, r: float, rgb: np.ndarray) -> float:
    """Fraction of the pixels within ``r`` of ``(cx, cy)`` that have the colour ``rgb``."""
    ys, xs = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= r * r
    if not inside.any():
        return 0.0
    close = (np.abs(img[..., :3].astype(int) - rgb[None, None, :]) <= 40).all(-1)
    return float(close[inside].mean())


def test_page_in_headless_chromium(recorded, tmp_path: Path):
    from PIL import Image

    env, result, replay = recorded
    page = rp.write_replay(tmp_path / "replay.html", replay)
    last = STEPS
    # The page's layout: where the view sits (written by the page into <body data-view>); the world's
    # transform in it follows from the view size (the arena fitted with a 12-pixel margin).
    hash_ = f"world=0&paused=1&robot=1&size={VIEW[0]}x{VIEW[1]}&frame="
    dom, console = _browse(page, f"{hash_}{last}", tmp_path)
    _only_ready(console)
    assert f"frame {last} of {STEPS}" in console
    body = _body(dom)
    view = json.loads(body["view"])
    assert int(body["frame"]) == last, body
    W, H = replay.world["width"], replay.world["height"]
    scale = min((VIEW[0] - 24) / W, (VIEW[1] - 24) / H)
    assert view["scale"] == pytest.approx(scale)
    assert view["ox"] == pytest.approx((VIEW[0] - W * scale) / 2)
    assert view["oy"] == pytest.approx((VIEW[1] + H * scale) / 2)
    rgb = np.round(replay.colors * 255).astype(int)
    trace = np.asarray(result.trace["pose"])
    radius = env.config.robot.radius * view["scale"]
    assert radius > 5, view  # robots are big enough on screen to be told apart

    def pixel(xy: np.ndarray) -> tuple[float, float]:
        return (
            view["left"] + view["ox"] + xy[0] * view["scale"],
            view["top"] + view["oy"] - xy[1] * view["scale"],
        )

    shots = {}
    for frame in (0, last):
        shot = tmp_path / f"frame{frame}.png"
        _, console = _browse(page, f"{hash_}{frame}", tmp_path, screenshot=shot)
        _only_ready(console)
        assert f"ready: frame {frame} " in console, console
        img = np.asarray(Image.open(shot).convert("RGB"))
        assert img.shape[:2] == (WINDOW[1], WINDOW[0])
        shots[frame] = img
        checked = 0
        for a in range(env.num_agents):
            if np.isnan(replay.pose[frame, 0, a, 0]):
                continue
            # Where the rollout put robot a (unquantized), on the screenshot: its colour is there.
            cx, cy = pixel(trace[frame, 0, a, :2])
            others = [
                b
                for b in range(env.num_agents)
                if b != a and np.linalg.norm(trace[frame, 0, b, :2] - trace[frame, 0, a, :2]) < 0.5
            ]
            if others:
                continue  # touching robots cover each other
            frac = _disc_fraction(img, cx, cy, 0.6 * radius, rgb[a])
            assert frac > 0.5, (frame, a, frac, (cx, cy))
            checked += 1
        assert checked >= env.num_agents - 1, (frame, checked)
    # And not where it was at the other frame, when it moved well away from there.
    for a in range(env.num_agents):
        p0, p1 = trace[0, 0, a, :2], trace[last, 0, a, :2]
        if np.linalg.norm(p1 - p0) < 4 * env.config.robot.radius:
            continue
        if np.linalg.norm(trace[0, 0, :, :2] - p1, axis=-1).min() < 0.6:
            continue
        cx, cy = pixel(p1)
        assert _disc_fraction(shots[0], cx, cy, 0.6 * radius, rgb[a]) < 0.2, a


# --------------------------------------------------------------------------------------------------
# Bad input: what eval refuses, replay refuses with the same message; outputs checked first


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """stderr of ``mjnav argv``, which must exit 2 without a traceback (argparse errors too)."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    assert code == 2, argv
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


BAD_INPUTS = [
    (["--policy", "scriptd"], "did you mean 'scripted'"),
    (["--policy", "scripted", "--world", "atlantis"], "unknown world"),
    (["--policy", "scripted", "--world", "tube", "--agents", "9"], "nodes"),
    (["--policy", "scripted", "--world", "tube", "--beams", "0"], "positive integer"),
    (["--policy", "scripted", "--world", "tube", "--worlds", "-1"], "positive integer"),
    (["--policy", "scripted", "--world", "tube", "--seed", "x"], "seed"),
    (["--policy", "scripted", "--world", "tube", "--dynamics", "legs"], "legs"),
    (["--policy", "scripted", "--world", "tube", "--engine", "gpu"], "gpu"),
    # A policy directory without a run in it (eval's check of a mismatched policy is the same code,
    # rollout_env, and loads the policy's parameters: seconds, so test_eval_cli covers it).
    (["--policy", "{empty_dir}", "--world", "tube"], "config.json"),
]


@pytest.mark.parametrize("args, needle", BAD_INPUTS)
def test_replay_refuses_what_eval_refuses(capsys, tmp_path, args, needle):
    (tmp_path / "empty").mkdir()
    args = [a.format(empty_dir=tmp_path / "empty") for a in args]
    e = _err(capsys, ["eval", *args]).strip().splitlines()[-1]
    r = _err(capsys, ["replay", *args, "-o", str(tmp_path / "r.html")]).strip().splitlines()[-1]
    assert needle in e
    # The error line (argparse prints each command's usage above it) is eval's, word for word.
    assert r == e.replace("mjnav eval", "mjnav replay")
    assert not (tmp_path / "r.html").exists()


def test_output_page_is_checked_before_any_rollout(capsys, tmp_path):
    base = ["replay", "--policy", "scripted", "--world", "tube"]
    existing = tmp_path / "r.html"
    existing.write_text("keep")
    err = _err(capsys, [*base, "-o", str(existing)])
    assert "already exists; pass --force" in err and existing.read_text() == "keep"
    assert ".html" in _err(capsys, [*base, "-o", str(tmp_path / "r.txt")])
    afile = tmp_path / "a_file"
    afile.write_text("x")
    assert "is a file" in _err(capsys, [*base, "-o", str(afile / "r.html")])
    if Path("/proc").is_dir():
        assert "cannot write" in _err(capsys, [*base, "-o", "/proc/r.html"])
    # With --force the page passes its check and the next check (the world) is what fails.
    err = _err(capsys, [*base[:-1], "atlantis", "-o", str(existing), "--force"])
    assert "unknown world" in err and existing.read_text() == "keep"
    # eval --replay: the same checks.
    ev = ["eval", "--policy", "scripted", "--world", "tube"]
    assert "already exists" in _err(capsys, [*ev, "--replay", str(existing)])
    assert ".html" in _err(capsys, [*ev, "--replay", str(tmp_path / "r.json")])


def test_rays_of_a_robot_that_does_not_exist(capsys, tmp_path):
    base = ["replay", "--policy", "scripted", "--world", "tube", "--beams", "8"]
    out = str(tmp_path / "r.html")
    assert "robot 2 does not exist" in _err(capsys, [*base, "--rays", "2", "-o", out])
    err = _err(capsys, [*base, "--worlds", "2", "--rays-world", "2", "-o", out])
    assert "world 2 does not exist" in err
    assert not Path(out).exists()


def test_page_plays_and_jumps_in_headless_chromium(recorded, tmp_path: Path):
    env, _, replay = recorded
    page = rp.write_replay(tmp_path / "replay.html", replay)
    # Playing at 2x is 8 frames per second of (virtual) time; at the last frame it stops.
    dom, console = _browse(page, "frame=0&paused=0&speed=2", tmp_path, virtual_ms=1000)
    _only_ready(console)
    assert 7 <= int(_body(dom)["frame"]) <= 9, _body(dom)
    dom, console = _browse(page, "frame=50&paused=0&speed=16", tmp_path, virtual_ms=3000)
    _only_ready(console)
    assert int(_body(dom)["frame"]) == STEPS
    # #episode=E (what a click on the table's row does): its world, robot and first frame, its row
    # marked as the current one.
    ep = replay.episodes
    e = int(np.nonzero(ep["start_frame"] > 0)[0][-1])
    dom, console = _browse(page, f"episode={e}", tmp_path)
    _only_ready(console)
    body = _body(dom)
    assert (int(body["world"]), int(body["robot"]), int(body["frame"])) == (
        ep["world"][e],
        ep["agent"][e],
        ep["start_frame"][e],
    )
    assert re.search(rf'class="ep cur" data-e="{e}"', dom)


@pytest.mark.slow
def test_replay_and_eval_replay_commands(capsys, tmp_path, small_world):
    # The commands end to end (a rollout each: compilation dominates, so marked slow). The replay
    # records what the `recorded` fixture does (small world, worlds, steps, robot 1's rays), so
    # its program is compiled once for both.
    world = tmp_path / "small.yaml"
    small_world.save(world)
    args = ["--policy", "scripted", "--world", str(world), "--beams", str(SMALL_BEAMS)]
    page = tmp_path / "replay.html"
    argv = ["replay", *args, "--worlds", str(WORLDS), "--steps", str(STEPS), "--rays", "1"]
    assert main([*argv, "-o", str(page)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {page}" in out and "rays of robot 1 in world 0" in out
    r = rp.read_replay(page)
    assert r.frames == STEPS + 1 and r.rays.shape == (STEPS + 1, SMALL_BEAMS)
    assert r.meta["rays_robot"] == 1
    common = ["--policy", "scripted", "--world", "tube", "--beams", "8", "--worlds", "1"]
    # eval --replay: the evaluation's chunks, every step of them, in one page.
    ev = tmp_path / "eval.html"
    bag = tmp_path / "eval.mcap"  # and the same rollout as a ROS 2 bag (docs/interop.md)
    argv = ["eval", *common, "--episodes", "1", "--chunk", "30", "--replay", str(ev)]
    assert main([*argv, "--bag", str(bag)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {ev}" in out and f"wrote {bag}: ROS 2 bag (MCAP)" in out
    r = rp.read_replay(ev)
    assert (r.frames - 1) % 30 == 0 and (r.episodes["outcome"] > 0).sum() >= 1
    assert r.meta["rays_world"] == 0 and r.meta["rays_robot"] == 0
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/world_0/robot_1/scan"] == counts["/world_0/robot_0/cmd_vel"] == r.frames - 1


@pytest.mark.parametrize("case", ["no_rays", "no_episodes", "parked"])
def test_edge_case_pages_open_without_errors(tmp_path: Path, case: str):
    # No recorded scans, no agent-episode at all, and the selected robot parked (no position).
    r = _synthetic(rays=case != "no_rays")
    if case == "no_episodes":
        r.episodes = {k: v[:0] for k, v in r.episodes.items()}
        r.paths = []
    page = rp.write_replay(tmp_path / "r.html", r)
    hash_ = "world=1&frame=2&robot=2&paused=1" if case == "parked" else "frame=6"
    dom, console = _browse(page, hash_, tmp_path)
    _only_ready(console)
    body = _body(dom)
    assert int(body["frame"]) == (2 if case == "parked" else 6)
    if case == "parked":
        assert "parked" in dom
