"""``--env KEY=VALUE`` is checked where it is parsed: the field, its type, and keys the run owns."""

from __future__ import annotations

import pytest

from mjnav.errors import ConfigError
from mjnav.learn.config import make_config, parse_config_override, parse_env_override


def test_owned_key_points_to_set():
    with pytest.raises(ConfigError, match=r"--set num_beams=32"):
        parse_env_override("lidar.num_beams=32")


def test_wrong_type_names_field_type_and_value():
    with pytest.raises(ConfigError) as e:
        parse_env_override("lidar.noise=abc")
    text = str(e.value)
    assert "lidar.noise" in text and "'abc'" in text and "number" in text
    assert "ConfigDict" not in text


def test_good_overrides_parse():
    assert parse_env_override("dynamics=wheeled") == ("dynamics", "wheeled")
    assert parse_env_override("lidar.noise=0.02") == ("lidar.noise", 0.02)


def test_lidar_pool_is_a_checked_setting():
    assert parse_config_override("lidar_pool=8") == ("lidar_pool", 8)
    assert make_config("smoke", lidar_pool=2).lidar_pool == 2
    with pytest.raises(ConfigError, match="lidar_pool"):
        make_config("smoke", lidar_pool=0)
    with pytest.raises(ConfigError, match="lidar_pool"):
        make_config("smoke", lidar_pool=16)  # 64 beams / 16 leaves 4 positions for the convs
