"""Evaluation builds the environment in the policy's action space (a DDQN run is discrete)."""

from __future__ import annotations

import json

from mjnav.eval.evaluate import policy_action_space


def test_action_space_comes_from_the_policy_spec(tmp_path):
    ddqn = tmp_path / "ddqn"
    ddqn.mkdir()
    (ddqn / "network.json").write_text(json.dumps({"num_beams": 64, "action_space": "discrete"}))
    ppo = tmp_path / "ppo"
    ppo.mkdir()
    (ppo / "network.json").write_text(json.dumps({"num_beams": 64}))
    assert policy_action_space(str(ddqn)) == "discrete"
    assert policy_action_space(str(ppo)) == "continuous"
    assert policy_action_space("scripted") == "continuous"
    assert policy_action_space(str(tmp_path / "missing")) == "continuous"
