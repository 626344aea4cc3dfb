"""A policy argument is resolved once (issue 31 §1 and §5): ``RUN``, ``RUN@best``, ``RUN@latest`` and
``RUN@UPDATE`` choose the weights, every command says on one line which update and agent-steps it
loaded, and a folder inside a run (``RUN/best``, ``RUN/checkpoints/143``) is answered with the
``@`` spelling instead of "config.json: missing"."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from mjnav.cli.main import main
from mjnav.errors import MjnavError
from mjnav.eval.evaluate import resolve_policy
from mjnav.learn.runs import load_run, resolve_run

BEAMS = 64  # the smallest shipped beam count (16 leaves a zero-size layer Orbax cannot save)
SPEC = {
    "name": "mjnav.lidar_ppo",
    "version": 1,
    "num_beams": BEAMS,
    "frames": 4,
    "action_space": "continuous",
    "num_discrete": 10,
    "std_type": "param",
    "init_noise_std": 1.0,
    "min_std": 0.001,
    "kernel_init": "orthogonal",
    "obs_key": "state",
}


def _scaled(params, factor: float):
    """``params`` with every array times ``factor`` (so each checkpoint's weights differ)."""
    return jax.tree.map(lambda x: np.asarray(x) * factor, params)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A run with final params, checkpoints 10 and 20, best 15 and a curve (no training)."""
    import orbax.checkpoint as ocp
    from flax import serialization

    from mjnav.learn.config import TrainConfig
    from mjnav.learn.networks import network_factory_from_spec
    from mjnav.learn.runs import checkpoint_manager, param_template, save_run, write_best

    path = tmp_path_factory.mktemp("runs") / "R"
    params = param_template(network_factory_from_spec(SPEC), 4 * (BEAMS + 5))
    curve = [{"update": u, "agent_steps": 64 * u} for u in (5, 10, 15, 20, 25)]
    save_run(path, TrainConfig(num_beams=BEAMS), params, SPEC, curve)
    for folder, step in (("checkpoints", 10), ("checkpoints", 20), ("best", 15)):
        state = {
            "normalizer_params": serialization.to_state_dict(params[0]),
            "params": {"policy": _scaled(params[1], step), "value": params[2]},
        }
        manager = checkpoint_manager(path / folder)
        manager.save(step, args=ocp.args.StandardSave(state))
        manager.wait_until_finished()
    write_best(path, {"update": 15, "agent_steps": 960, "success": 0.5})
    return path


def _kernel(params) -> float:
    """One number of the policy weights, telling checkpoints apart."""
    return float(np.abs(jax.tree.leaves(params[1])[-1]).sum())


def test_each_choice_names_its_update_and_agent_steps(run):
    final = resolve_run(run)
    assert (final.source, final.update, final.agent_steps) == ("params.msgpack", 25, 1600)
    best = resolve_run(f"{run}@best")
    assert (best.source, best.update, best.agent_steps) == ("best/15", 15, 960)
    latest = resolve_run(f"{run}@latest")
    assert (latest.source, latest.update, latest.agent_steps) == ("checkpoints/20", 20, 1280)
    ten = resolve_run(f"{run}@10")
    assert (ten.source, ten.update, ten.agent_steps) == ("checkpoints/10", 10, 640)
    assert (
        f"policy {run}@best: update 15, 960 agent-steps ({run / 'best/15'})" == best.loaded_line()
    )


def test_the_chosen_weights_are_the_ones_read(run):
    base = _kernel(load_run(run)[2])
    for choice, factor in (("best", 15), ("latest", 20), ("10", 10)):
        assert _kernel(resolve_run(f"{run}@{choice}").params()) == pytest.approx(factor * base)
    assert _kernel(load_run(f"{run}@best")[2]) == pytest.approx(15 * base)


@pytest.mark.parametrize(
    "arg, says",
    [
        ("{run}@143", "has no checkpoint of update 143; it keeps checkpoints 10, 20 and best 15"),
        ("{run}@bset", "unknown checkpoint 'bset' after @; expected RUN, RUN@best, RUN@latest"),
        ("{run}/best", "a folder inside a run; pass {run}@best to use those weights"),
        ("{run}/best/15", "a folder inside a run; pass {run}@best to use those weights"),
        ("{run}/checkpoints/20", "a folder inside a run; pass {run}@20 to use those weights"),
        ("{run}/checkpoints", "a folder inside a run; pass {run}@latest"),
    ],
)
def test_a_wrong_choice_says_what_the_run_keeps(run, arg, says):
    with pytest.raises(MjnavError) as e:
        resolve_policy(arg.format(run=run))
    assert says.format(run=run) in str(e.value) and "config.json: missing" not in str(e.value)


def test_a_shipped_policy_has_no_checkpoints(tmp_path):
    from mjnav.paths import DEFAULT_POLICY

    with pytest.raises(MjnavError, match="keeps no checkpoints"):
        resolve_run(f"{DEFAULT_POLICY}@latest")
    shipped = resolve_run(DEFAULT_POLICY)  # its card says what it was trained for
    assert shipped.source == "policy.msgpack" and shipped.update == 47
    assert shipped.agent_steps == 11935744 and shipped.num_beams == 1081


def test_builtin_policies_resolve_without_a_run():
    p = resolve_policy("scripted")
    assert p.run is None and p.loaded_line() is None and p.beams_or(None) == 1081
    with pytest.raises(MjnavError, match="did you mean 'scripted'"):
        resolve_policy("scriptd")


def test_export_policy_prints_the_update_it_loaded(run, tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["export-policy", f"{run}@best", "-o", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"policy {run}@best: update 15, 960 agent-steps ({run / 'best/15'})"
    assert out.is_file()


def test_eval_refuses_a_folder_inside_a_run_before_any_work(run, capsys):
    assert main(["eval", "--policy", str(run / "best"), "--world", "tube"]) == 2
    err = capsys.readouterr().err
    assert f"pass {run}@best to use those weights" in err and err.count("\n") == 1


def test_card_of_the_shipped_policy_is_readable_json():
    from mjnav.paths import DEFAULT_POLICY

    card = json.loads((Path(DEFAULT_POLICY) / "card.json").read_text())
    assert card["last_update"]["update"] == 47


def test_ship_policy_takes_a_checkpoint_choice(run, tmp_path):
    from mjnav.learn.runs import ship_policy

    dest = ship_policy(f"{run}@10", tmp_path / "p10")
    card = json.loads((dest / "card.json").read_text())
    assert card["checkpoint"] == 10 and card["last_update"]["update"] == 10
    assert card["source_run"] == str(run)
    best = ship_policy(run, tmp_path / "pbest", best=True)
    assert json.loads((best / "card.json").read_text())["checkpoint"] == 15
    base = _kernel(load_run(run)[2])
    assert _kernel(load_run(best)[2]) == pytest.approx(15 * base)
