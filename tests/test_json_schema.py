"""One JSON schema (issue 31 §3, §4; docs/json.md): every JSON the CLI writes names its schema,
shares its names across commands (``rate_ci95``, ``num_agents``), states outcomes as words, holds a
per-episode path ratio, and carries no float noise; card.json and best.json neither."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from mjnav.cli import main
from mjnav.eval.schema import OUTCOMES, check, stamp

NUMBER = re.compile(r"-?\d+\.\d+(?:e-?\d+)?")


def _noisy(text: str, digits: int = 8) -> list[str]:
    """The numbers of ``text`` written with more than ``digits`` significant digits."""
    return [
        n
        for n in NUMBER.findall(text)
        if len(n.split("e")[0].strip("-").replace(".", "").strip("0")) > digits
    ]


def test_check_names_what_a_file_lacks():
    assert check({"world": "tube"})[0].startswith("schema: missing")
    assert "schema: unknown 'mjnav.eval/9'" in check({"schema": "mjnav.eval/9"})[0]
    bad = stamp("mjnav.eval", {"world": "w", "rates": {"goals": 1.0}})
    problems = check(bad)
    assert "num_agents: missing" in problems and any("rates.goals" in p for p in problems)
    extra = stamp("mjnav.bench", {"world": "w", "num_agents": 1, "num_worlds": 1, "steps": 2})
    assert check({**extra, "clearance_m": [0.3]}) == []  # fields may be added within a version


def test_eval_json_follows_the_schema(tmp_path: Path, capsys):
    out = tmp_path / "r.json"
    argv = ["eval", "--policy", "scripted", "--world", "tube", "--num-worlds", "1"]
    argv += ["--episodes", "2", "--max-steps", "40", "--chunk", "40", "--per-episode"]
    assert main([*argv, "--json", str(out)]) == 0
    text = out.read_text()
    d = json.loads(text)
    assert d["schema"] == "mjnav.eval/1" and check(d) == [], check(d)
    assert d["policy"] == "scripted" and set(d["per_episode"]["outcome"]) <= set(OUTCOMES)
    per = d["per_episode"]
    for i, o in enumerate(per["outcome"]):
        assert (per["path_ratio"][i] is None) == (o != "goal")
    assert not _noisy(text), _noisy(text)[:5]


def test_transfer_json_shares_the_names_of_eval():
    from mjnav.eval.transfer import transfer_json

    row = {
        "world": "swap",
        "agents": 16,
        "setting": "planar/mjx",
        "episodes": 3,
        "rates": {"goal": 2 / 3, "timeout": 0.0, "collision": float("nan")},
        "cis": {"goal": [0.2076680198, 0.9385072387]},
        "wall_s": 12.3456789,
    }
    d = json.loads(json.dumps(transfer_json([row], "assets/policies/default")))
    assert d["schema"] == "mjnav.transfer/1" and check(d) == [], check(d)
    r = d["rows"][0]
    assert r["num_agents"] == 16 and r["rate_ci95"] == {"goal": [0.2077, 0.9385]}
    assert "cis" not in r and "agents" not in r


def test_bench_train_and_cost_lines_are_stamped_and_rounded(monkeypatch):
    """The JSON line of bench, bench-train and bench-train --cost: schema first, no float noise."""
    import mjnav.eval.bench as bench
    import mjnav.eval.cost as cost

    seen = {}
    monkeypatch.setattr(bench, "_timing_lines", lambda *a: [])
    env_keys = dict(device_kind="cpu", platform="cpu", device_count=1, devices_used=1)
    env_keys.update(jax_version="x", mujoco_version="x", brax_version="x", python_version="x")
    settings = dict(algo="ppo", worlds=["tube:2:4"], agents=8, num_beams=64, unroll_length=4)
    settings.update(minibatch_size=8, num_updates_per_batch=1, compute_dtype="float32")
    r = {**env_keys, **settings, "world": "tube", "world_name": "tube", "num_worlds": 2}
    r.update(num_agents=2, lidar_backend="caster", steps=5, repeats=1)
    seen["bench"] = bench.format_report(r).splitlines()[-1]
    t = {**env_keys, **settings, "agent_steps_per_s": 1234.5678901234, "time_s": 0.1}
    t.update(agent_steps_per_update=32, compile_s=19.250550456000383, reset_s=1.0, times_s=[0.1])
    seen["bench-train"] = bench.format_train_report(t).splitlines()[-1]
    half = {"flops_per_agent_step": 1e6 / 3, "bytes_per_agent_step": 2e3 / 3, "compile_s": 1 / 3}
    c = {**settings, "lidar_pool": 1, "backend": "cpu", "halves": {"rollout": half}}
    c.update(flops_per_agent_step=1e6 / 3, bytes_per_agent_step=2e3 / 3)
    seen["cost"] = cost.format_cost_report(c).splitlines()[-1]
    for kind, line in seen.items():
        d = json.loads(line)
        assert d["schema"] == f"mjnav.{kind}/1" and list(d)[0] == "schema"
        assert check(d) == [], (kind, check(d))
        assert not _noisy(line, 7), (kind, _noisy(line, 7))


def test_shipped_cards_have_no_float_noise_or_old_option_names():
    from mjnav.paths import POLICIES_DIR

    cards = sorted(Path(POLICIES_DIR).glob("*/card.json"))
    assert cards
    for card in cards:
        text = card.read_text()
        assert not _noisy(text, 7), (card, _noisy(text, 7)[:5])
        assert "--worlds 8 " not in text, card


def test_best_json_has_no_float_noise(tmp_path: Path):
    from mjnav.learn.runs import write_best

    write_best(tmp_path, {"update": 3, "success": float(np.float32(0.6)), "agent_steps": 192})
    text = (tmp_path / "best.json").read_text()
    assert '"success": 0.6' in text and not _noisy(text, 7)
