"""Registry of environments, in the style of mujoco_playground: every shipped world is an environment.

``mjnav.load(name, config_overrides=None, **kw)`` builds the environment of a registered world, as
``mujoco_playground.registry.load`` does; :func:`get_default_config` gives its configuration to edit
first. ``ALL_ENVS`` lists the registered names; procedural worlds (``procgen-<seed>[-<agents>]``) load
too, without being listed. Example::

    import mjnav
    from mjnav.sim import registry
    cfg = registry.get_default_config("swap")
    cfg.lidar.num_beams = 64
    env = mjnav.load("swap", config=cfg, num_agents=8)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ml_collections import config_dict

from mjnav.errors import ConfigError, WorldError
from mjnav.sim.env import NavEnv, default_config
from mjnav.worlds import get_world, list_worlds

# World name -> (environment class, default-config factory). Every shipped world is a NavEnv with the
# shared default configuration; a world with its own defaults would register its own factory here.
_REGISTRY: dict[str, tuple[type[NavEnv], Callable[[], config_dict.ConfigDict]]] = {
    name: (NavEnv, default_config) for name in list_worlds()
}
ALL_ENVS: tuple[str, ...] = tuple(_REGISTRY)


def _entry(name: str) -> tuple[type[NavEnv], Callable[[], config_dict.ConfigDict]]:
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name.startswith("procgen"):
        return NavEnv, default_config
    raise WorldError(name, "", f"unknown environment (registered: {', '.join(ALL_ENVS)})")


def agent_counts(name: str) -> tuple[int, ...]:
    """The agent counts of a registered world (the paper's rows; the first is the default)."""
    _entry(name)
    return get_world(name).agent_counts


def get_default_config(name: str) -> config_dict.ConfigDict:
    """The default configuration of the registered environment ``name`` (a fresh copy to edit)."""
    return _entry(name)[1]()


def load(
    name: str,
    config: config_dict.ConfigDict | None = None,
    config_overrides: dict[str, Any] | None = None,
    *,
    num_agents: int | None = None,
    **kw: Any,
) -> NavEnv:
    """Build the environment of the registered world ``name``.

    Args:
      name: a registered world (``ALL_ENVS``) or ``procgen-<seed>[-<agents>]``.
      config: a full configuration (default: :func:`get_default_config`).
      config_overrides: dotted keys applied on top (``{"lidar.num_beams": 64}``).
      num_agents: robots (default: the world's first agent count).
      **kw: more overrides, ``__`` standing for the dot (``lidar__num_beams=64``).

    Raises:
      WorldError: ``name`` is not registered.
      ConfigError: ``config`` is not a ConfigDict, or a bad override (names the key, the expected type and the value).
    """
    cls, factory = _entry(name)
    if config is not None and not isinstance(config, config_dict.ConfigDict):
        raise ConfigError(
            "config", f"expected a ConfigDict, got {config!r} (pass num_agents=N by keyword)"
        )
    overrides = dict(config_overrides or {})
    overrides.update(kw)
    return cls(
        name,
        num_agents,
        config=config if config is not None else factory(),
        config_overrides=overrides,
    )


__all__ = ["ALL_ENVS", "agent_counts", "get_default_config", "load"]
