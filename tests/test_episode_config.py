"""EpisodeConfig: checks on construction and loadable as a `[episode]` TOML table."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field

import pytest

from cell.config import _merge
from cell.episode_config import EpisodeConfig
from policy.errors import InputError


@dataclass(frozen=True)
class _Nesting:
    """Stands for CellConfig with its `episode` field."""

    episode: EpisodeConfig = field(default_factory=EpisodeConfig)


def test_toml_table_overrides_only_what_it_names():
    raw = tomllib.loads('[episode]\nbuffer_cm = 1\npolicy = "bestfit"\ntilt_limit_deg = 5.5\nmax_items = 12\n')
    cfg = _merge(_Nesting(), raw, "").episode
    assert cfg == dataclasses.replace(EpisodeConfig(), buffer_cm=1.0, policy="bestfit", tilt_limit_deg=5.5, max_items=12)


@pytest.mark.parametrize("table,message", [
    ("buffer_cm = -1", "buffer"),
    ("buffer_cm = 9", "buffer"),
    ("max_items = -1", "max items"),
    ("tilt_limit_deg = 0", "tilt_limit_deg"),
    ("settle_s = -2", "settle_s"),
    ('buffer_cm = "wide"', "must be a number"),
    ("nosuch = 1", "unknown config key"),
])
def test_bad_values_are_input_errors(table, message):
    with pytest.raises(InputError, match=message):
        _merge(_Nesting(), tomllib.loads(f"[episode]\n{table}\n"), "")
