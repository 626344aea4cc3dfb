"""The PettingZoo and JaxMARL adapters check actions with one checker and the same messages: a dict
keyed by agent name, no unknown or missing agent, the right shape and dtype, and (on concrete values)
finite, in-bounds values. Under ``jit`` the structure is checked at trace time and values are
NavEnv's (clipped, NaN = stop)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import numpy as np
import pytest

from mjnav.errors import MjnavError
from mjnav.interop.actions import check_actions
from mjnav.worlds.schema import World

pytest.importorskip("pettingzoo")
import mjnav.interop.jaxmarl as marl  # noqa: E402
from mjnav.interop.pettingzoo import MjnavParallelEnv  # noqa: E402

OVERRIDES = {"lidar.num_beams": 16, "max_steps": 12}
SPEC = "2 finite numbers in [-1, 1] (v, omega), shape (2,)"


@pytest.fixture(scope="module")
def pz(small_world: World) -> MjnavParallelEnv:
    return MjnavParallelEnv(small_world, 2, config_overrides=OVERRIDES)


@pytest.fixture(scope="module")
def jm(small_world: World) -> Any:
    return marl.MjnavMultiAgentEnv(small_world, 2, config_overrides=OVERRIDES)


def _good(agents: list[str]) -> dict[str, np.ndarray]:
    return {a: np.array([0.2, -0.1], np.float32) for a in agents}


# name -> (the actions, made from the agent names; the message, with {a} the first agent)
Case = tuple[Callable[[list[str]], Any], str]
STRUCTURE: dict[str, Case] = {
    "array": (
        lambda ag: np.zeros((len(ag), 2), np.float32),
        "actions must be a dict {{agent name: action}} ({a} ... {b}), got an array of shape (2, 2)",
    ),
    "unknown": (lambda ag: {**_good(ag), "nobody": np.zeros(2)}, "actions for unknown agents"),
    "missing": (
        lambda ag: {a: v for a, v in _good(ag).items() if a != ag[0]},
        "no action for live agents ['{a}']",
    ),
    "shape": (
        lambda ag: {**_good(ag), ag[0]: np.zeros(3, np.float32)},
        "{a}: action must be " + SPEC + ", got shape (3,) (float32)",
    ),
}
VALUES: dict[str, Case] = {
    "nan": (lambda ag: {**_good(ag), ag[0]: np.array([np.nan, 0.0])}, "got [nan, 0.0]"),
    "out_of_bounds": (lambda ag: {**_good(ag), ag[0]: np.array([1.5, 0.0])}, "got [1.5, 0.0]"),
}
CASES = {**STRUCTURE, **VALUES}


def _needle(text: str, agents: list[str]) -> str:
    return text.format(a=agents[0], b=agents[-1])


@pytest.mark.parametrize("case", sorted(CASES))
def test_pettingzoo_refuses(pz: MjnavParallelEnv, case: str) -> None:
    make, needle = CASES[case]
    pz.reset(seed=0)
    with pytest.raises(MjnavError) as info:
        pz.step(make(pz.possible_agents))
    assert _needle(needle, pz.possible_agents) in str(info.value)
    assert f"action must be {SPEC}" in str(info.value) or case in STRUCTURE


@pytest.mark.parametrize("case", sorted(CASES))
def test_jaxmarl_refuses_the_same_outside_jit(jm: Any, case: str) -> None:
    make, needle = CASES[case]
    _, state = jm.reset(jax.random.PRNGKey(0))
    with pytest.raises(MjnavError) as info:
        jm.step(jax.random.PRNGKey(1), state, make(jm.agents))
    assert _needle(needle, jm.agents) in str(info.value)


@pytest.mark.parametrize("case", sorted(STRUCTURE))
def test_jaxmarl_refuses_the_structure_at_trace_time(jm: Any, case: str) -> None:
    make, needle = STRUCTURE[case]
    _, state = jm.reset(jax.random.PRNGKey(0))
    traced = (
        {k: jax.numpy.asarray(v) for k, v in make(jm.agents).items()} if case != "array" else None
    )
    actions = traced if traced is not None else jax.numpy.zeros((2, 2))
    with pytest.raises(MjnavError) as info:
        jax.jit(jm.step)(jax.random.PRNGKey(1), state, actions)
    assert _needle(needle, jm.agents) in str(info.value)


def test_jaxmarl_values_under_jit_are_navenvs(jm: Any) -> None:
    """Inside a trace a value cannot raise: out of bounds is clipped, NaN is the stop command."""
    _, state = jm.reset(jax.random.PRNGKey(0))
    step = jax.jit(jm.step)
    key = jax.random.PRNGKey(1)

    def after(first: list[float]) -> np.ndarray:
        acts = {**_good(jm.agents), jm.agents[0]: jax.numpy.asarray(first, jax.numpy.float32)}
        _, s, _, _, _ = step(key, state, acts)
        return np.asarray(s.nav.info["cmd"])

    np.testing.assert_array_equal(after([1.5, 0.3]), after([1.0, 0.3]))
    np.testing.assert_array_equal(after([np.nan, 0.3]), after([-1.0, 0.0]))
    assert np.isfinite(after([np.nan, 0.3])).all()


def test_discrete_and_odd_inputs() -> None:
    agents = ["r0", "r1"]
    kw = dict(continuous=False, num_discrete=10)
    out = check_actions({"r0": np.int64(3), "r1": [7]}, agents, **kw)
    assert int(out["r0"]) == 3 and out["r1"].shape == (1,)
    with pytest.raises(MjnavError, match=r"r0: action must be an integer index in \[0, 10\)"):
        check_actions({"r0": 10, "r1": 0}, agents, **kw)
    with pytest.raises(MjnavError, match=r"r0: action must be an integer index .*float"):
        check_actions({"r0": 3.0, "r1": 0}, agents, **kw)
    with pytest.raises(MjnavError, match="got list"):
        check_actions([0, 1], agents, **kw)
    # PettingZoo's finished agents may still be given an action: accepted and dropped.
    assert list(check_actions({"r0": 1, "r1": 2}, agents, ["r1"], **kw)) == ["r1"]
    with pytest.raises(MjnavError, match="r0: action must be 2 finite numbers"):
        check_actions({"r0": [[0.1, 0.2]], "r1": [0, 0]}, agents, continuous=True, num_discrete=10)
