"""EpisodeConfig: checks on construction and loadable as a `[episode]` TOML table; the cell
config file sets it and perception's settings, and the CLI flags override it."""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
from dataclasses import dataclass, field

import pytest

from cell.commands.episode_args import episode_config
from cell.config import CellConfig, _merge
from cell.episode_config import EpisodeConfig
from policy.errors import InputError


@dataclass(frozen=True)
class _Nesting:
    """Stands for CellConfig with its `episode` field (building a real one checks the robot)."""

    episode: EpisodeConfig = field(default_factory=EpisodeConfig)


def test_toml_table_overrides_only_what_it_names():
    raw = tomllib.loads('[episode]\nbuffer_cm = 1\npolicy = "bestfit"\ntilt_limit_deg = 5.5\nmax_items = 12\n')
    cfg = _merge(_Nesting(), raw, "").episode
    assert cfg == dataclasses.replace(EpisodeConfig(), buffer_cm=1.0, policy="bestfit", tilt_limit_deg=5.5, max_items=12)


@pytest.mark.parametrize("table,message", [
    ("buffer_cm = -1", "buffer"),
    ("buffer_cm = 9", "buffer"),
    ("max_items = -1", r"max_items must be an integer in \[0, 100000\]"),
    ("tilt_limit_deg = 0", "tilt_limit_deg"),
    ("settle_s = -2", "settle_s"),
    ("support_margin_cells = -0.5", "support_margin_cells"),
    ("support_margin_cells = nan", "support_margin_cells"),
    ("support_erosion_cells = -1", "support_erosion_cells"),
    ('buffer_cm = "wide"', "must be a number"),
    ("nosuch = 1", "unknown config key"),
])
def test_bad_values_are_input_errors(table, message):
    with pytest.raises(InputError, match=message):
        _merge(_Nesting(), tomllib.loads(f"[episode]\n{table}\n"), "")


def test_cell_config_file_sets_episode_and_perception_and_flags_override(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text('[episode]\nnoise = "none"\nbuffer_cm = 1.5\nseed = 4\n'
                    '[perception.picking]\nmin_face_px = 200\n[perception.heightmap]\nmedian_px = 3\n'
                    '[perception.measure]\nface_band_m = 0.003\n')
    cell = CellConfig.from_toml(path)
    assert cell.perception.picking.min_face_px == 200 and cell.perception.heightmap.median_px == 3
    assert cell.perception.measure.face_band_m == 0.003
    assert cell.perception.picking.max_tilt_deg == CellConfig().perception.picking.max_tilt_deg  # untouched
    flags = argparse.Namespace(seed=None, policy="bestfit", checkpoint=None, max_items=None, buffer_cm=None, noise=None)
    cfg = episode_config(flags, cell)
    assert (cfg.noise, cfg.buffer_cm, cfg.seed, cfg.policy) == ("none", 1.5, 4, "bestfit")
    path.write_text("[perception.picking]\nno_such_key = 1\n")
    with pytest.raises(InputError, match="perception.picking.no_such_key"):
        CellConfig.from_toml(path)
