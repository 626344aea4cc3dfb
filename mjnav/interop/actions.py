"""The one check of per-agent actions for the PettingZoo and JaxMARL adapters (docs/interop.md).

Both adapters take actions as a dict keyed by agent name. :func:`check_actions` refuses, with one
:class:`mjnav.errors.MjnavError` naming the agent and what is wrong:

* anything but a dict (an array of every agent's actions, a list);
* an action for an agent that does not exist, and a missing action for an agent that needs one;
* a wrong shape (continuous: ``(2,)``; discrete: ``()`` or ``(1,)``) or dtype (discrete: integer);
* on concrete values only: a non-finite or out-of-bounds continuous action (``[-1, 1]``), a
  discrete index outside ``[0, n)``.

Keys, shapes and dtypes are known while tracing, so under ``jax.jit`` (JaxMARL's ``step`` is jitted,
and so are the training loops that call it) they are checked once, at trace time. Values are not:
inside a trace an action is what NavEnv makes of it, a continuous action clipped to ``[-1, 1]`` and
a NaN one the stop command, and the check of values runs where they are concrete (PettingZoo's
``step``, a JaxMARL ``step`` called outside ``jit``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np

from mjnav.errors import MjnavError


def _concrete(x: Any) -> np.ndarray | None:
    """``x`` as a numpy array, or None while it is traced (its value unknown)."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def _names(agents: Sequence[str]) -> str:
    """``robot_0 ... robot_7`` (or the one agent), for messages."""
    return agents[0] if len(agents) == 1 else f"{agents[0]} ... {agents[-1]}"


def action_spec(continuous: bool, num_discrete: int) -> str:
    """What one agent's action is, in words."""
    if continuous:
        return "2 finite numbers in [-1, 1] (v, omega), shape (2,)"
    return f"an integer index in [0, {num_discrete}) (shape () or (1,))"


def check_actions(
    actions: Any,
    agents: Sequence[str],
    live: Sequence[str] | None = None,
    *,
    continuous: bool,
    num_discrete: int,
) -> dict[str, Any]:
    """The actions of ``live`` agents, checked (module docstring); an MjnavError otherwise.

    Args:
      actions: what the user passed to ``step``.
      agents: every agent name the env has (an action for another name is an error).
      live: the agents that need an action (default: all of ``agents``); actions for agents of
        ``agents`` that are not live are accepted and dropped (PettingZoo's finished agents).
      continuous: continuous ``(2,)`` actions, else discrete indices.
      num_discrete: the number of discrete actions.

    Returns:
      ``{agent: action}`` for the live agents: numpy arrays where the values were concrete, the
      traced arrays otherwise.
    """
    live = list(agents if live is None else live)
    if not isinstance(actions, Mapping):
        shape = getattr(actions, "shape", None)
        got = f"an array of shape {tuple(shape)}" if shape is not None else type(actions).__name__
        raise MjnavError(
            f"actions must be a dict {{agent name: action}} ({_names(list(agents))}), got {got}"
        )
    known = set(agents)
    unknown = [a for a in actions if not (isinstance(a, str) and a in known)]
    if unknown:
        raise MjnavError(
            f"actions for unknown agents {sorted(map(str, unknown))} (agents are "
            f"{_names(list(agents))})"
        )
    missing = [a for a in live if a not in actions]
    if missing:
        raise MjnavError(f"no action for live agents {missing}")
    spec = action_spec(continuous, num_discrete)
    out: dict[str, Any] = {}
    for a in live:
        act = actions[a]
        try:
            value = _concrete(act)
        except (TypeError, ValueError):  # ragged lists and the like
            raise MjnavError(f"{a}: action must be {spec}, got {act!r}") from None
        shape = tuple(value.shape if value is not None else act.shape)
        dtype = value.dtype if value is not None else act.dtype
        good_shape = shape == (2,) if continuous else shape in ((), (1,))
        numeric = np.issubdtype(dtype, np.number) and not np.issubdtype(dtype, np.complexfloating)
        good_dtype = numeric if continuous else np.issubdtype(dtype, np.integer)
        if not (good_shape and good_dtype):
            raise MjnavError(f"{a}: action must be {spec}, got shape {shape} ({dtype})")
        if value is not None:
            if continuous:
                ok = bool(np.all(np.isfinite(value)) and np.all(np.abs(value) <= 1.0))
            else:
                ok = bool(0 <= int(value.reshape(())) < num_discrete)
            if not ok:
                raise MjnavError(f"{a}: action must be {spec}, got {value.tolist()}")
        out[a] = value if value is not None else act
    return out


__all__ = ["action_spec", "check_actions"]
