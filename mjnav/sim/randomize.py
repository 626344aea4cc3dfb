"""Domain randomization: per-world-instance draws of dynamics, timing and sensing parameters.

One draw per world instance at ``reset`` (the instance keeps it while its agents restart), stored in
``state.info["dr"]`` so jitted code reads arrays only. With ``randomize.enabled = False`` the draw is
the nominal configuration, so the environment runs one code path either way.

Ranges (``[low, high]``, uniform; latency is an integer range, inclusive):

* ``mass_scale``: chassis mass and inertia factor (wheeled dynamics);
* ``wheel_friction``: wheel-floor sliding friction (wheeled);
* ``motor_gain_scale``: factor on the wheel servo gain (wheeled);
* ``motor_lag``: first-order lag of the wheel set-point, seconds (wheeled);
* ``latency_steps``: control steps between the policy's action and its execution;
* ``lidar_noise``: amplitude of the uniform range noise (m);
* ``beam_dropout``: probability that a beam returns nothing (reported as the maximum range);
* ``range_bias``: constant offset added to every range (m);
* ``goal_dist_noise``, ``goal_dir_noise``: standard deviations of the noise on the observed goal
  distance (m) and direction (rad), as a localisation (SLAM, AMCL) gives.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from ml_collections import config_dict

from mjnav.errors import ConfigError

RANGES = (
    "mass_scale",
    "wheel_friction",
    "motor_gain_scale",
    "motor_lag",
    "latency_steps",
    "lidar_noise",
    "beam_dropout",
    "range_bias",
    "goal_dist_noise",
    "goal_dir_noise",
)


def default_config() -> config_dict.ConfigDict:
    """The ``randomize`` section of the environment config (off by default)."""
    return config_dict.ConfigDict(
        dict(
            enabled=False,
            mass_scale=(0.8, 1.2),
            wheel_friction=(0.6, 1.2),
            motor_gain_scale=(0.7, 1.3),
            motor_lag=(0.02, 0.1),
            latency_steps=(0, 1),
            lidar_noise=(0.0, 0.04),
            beam_dropout=(0.0, 0.02),
            range_bias=(-0.02, 0.02),
            goal_dist_noise=(0.0, 0.05),
            goal_dir_noise=(0.0, 0.05),
        )
    )


def _pair(cfg: config_dict.ConfigDict, key: str) -> tuple[float, float]:
    value = cfg.randomize[key]
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"randomize.{key}", f"expected [low, high], got {value!r}") from None
    return lo, hi


def check(cfg: config_dict.ConfigDict) -> None:
    """Validate the ranges of ``cfg.randomize`` (ConfigError names the key and the values)."""
    for key in RANGES:
        lo, hi = _pair(cfg, key)
        if lo > hi:
            raise ConfigError(f"randomize.{key}", f"min {lo} > max {hi}")
        if key not in ("range_bias",) and lo < 0:
            raise ConfigError(f"randomize.{key}", f"must not be negative, got {lo}")
    lo, hi = _pair(cfg, "latency_steps")
    if lo != int(lo) or hi != int(hi):
        raise ConfigError("randomize.latency_steps", f"must be integers, got {lo}, {hi}")
    if hi > cfg.frames:
        raise ConfigError(
            "randomize.latency_steps",
            f"{int(hi)} steps is longer than the observation history ({cfg.frames} frames)",
        )
    if _pair(cfg, "beam_dropout")[1] > 1:
        raise ConfigError("randomize.beam_dropout", "a probability must be at most 1")
    if _pair(cfg, "mass_scale")[0] <= 0 or _pair(cfg, "motor_lag")[0] <= 0:
        raise ConfigError("randomize", "mass_scale and motor_lag must be positive")


def max_latency(cfg: config_dict.ConfigDict) -> int:
    """Longest latency the action queue must hold (0 without randomization)."""
    return int(_pair(cfg, "latency_steps")[1]) if cfg.randomize.enabled else 0


def nominal(cfg: config_dict.ConfigDict) -> dict[str, jax.Array]:
    """The draw of an unrandomized world: the configuration's own values."""
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return {
        "mass_scale": f(1.0),
        "wheel_friction": f(cfg.wheeled.wheel_friction),
        "motor_gain_scale": f(1.0),
        "motor_lag": f(cfg.wheeled.lag),
        "latency_steps": jnp.asarray(0, jnp.int32),
        "lidar_noise": f(cfg.lidar.noise),
        "beam_dropout": f(0.0),
        "range_bias": f(0.0),
        "goal_dist_noise": f(0.0),
        "goal_dir_noise": f(0.0),
    }


def sample(rng: jax.Array, cfg: config_dict.ConfigDict) -> dict[str, jax.Array]:
    """One world instance's draw (the nominal values when randomization is off)."""
    if not cfg.randomize.enabled:
        return nominal(cfg)
    keys = jax.random.split(rng, len(RANGES))
    out: dict[str, jax.Array] = {}
    for k, key in zip(keys, RANGES, strict=True):
        lo, hi = _pair(cfg, key)
        if key == "latency_steps":
            out[key] = jax.random.randint(k, (), int(lo), int(hi) + 1, dtype=jnp.int32)
        else:
            out[key] = jax.random.uniform(k, (), jnp.float32, lo, hi)
    return out


def apply_to_model(model: Any, index: Any, dr: dict[str, jax.Array], kv: float) -> Any:
    """The MJX model of one world with its draw applied, by the scene's dynamics model.

    Wheeled (:meth:`mjnav.sim.dynamics.Wheeled.randomize_model`): scales the chassis mass and
    inertia, sets the wheel-floor friction, the wheel servo gain (``kv * motor_gain_scale`` in both
    the gain and the velocity bias) and the set-point lag. Planar: the model is unchanged.
    """
    return index.dyn.randomize_model(model, index, dr, kv)


__all__ = [
    "RANGES",
    "apply_to_model",
    "check",
    "default_config",
    "max_latency",
    "nominal",
    "sample",
]
