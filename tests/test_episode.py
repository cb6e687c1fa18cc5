"""A whole pick-and-pack episode under ideal sensing, judged against the simulator's truth,
run through `gopt-cell run` twice to show the JSONL record is deterministic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cell.cli import main
from cell.records import read_jsonl, without_timings

pytestmark = pytest.mark.slow

SEED = 3
ITEMS = 5
# a short episode: a sparse pile of 8 boxes (quick to build) whose first five perception can pick
SPARSE_PILE = "[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n"
BIN_VOLUME_M3 = 0.56 * 0.365 * 0.21


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    config = tmp_path_factory.mktemp("config") / "sparse.toml"
    config.write_text(SPARSE_PILE)
    out = []
    for name in ("a", "b"):
        d = tmp_path_factory.mktemp(name)
        argv = ["run", "--episodes", "1", "--seed", str(SEED), "--policy", "bestfit", "--noise", "none",
                "--max-items", str(ITEMS), "--config", str(config), "--out", str(d), "--json"]
        assert main(argv) == 0
        out.append(read_jsonl(d / "episodes.jsonl"))
    return out


def test_ideal_sensing_episode_packs_every_item_accurately(runs):
    (r,) = runs[0]
    assert r["items_packed"] == ITEMS and r["success"] and r["failures"] == [], r["failures"]
    assert r["end_reason"] == "max_items"
    assert r["placement_error_mm"]["mean"] <= 3.0
    assert r["dim_error_mm"]["max"] <= 2.0
    assert r["heightmap_error_mm"]["mean"] <= 3.5
    # utilization is the true volume of the packed boxes over the bin's, all of them inside
    true_volume = sum(np.prod(np.array(it["true_mm"]) / 1000) for it in r["items"])
    assert r["utilization"] == pytest.approx(true_volume / BIN_VOLUME_M3, rel=1e-4)
    # the plan reserves whole cells around the measured box plus the buffer: never less
    assert r["planned_utilization"] > r["utilization"] and r["discretization_loss"] > 0
    assert r["sim_s"] > 0 and r["wall_s"] > 0


def test_same_seed_and_config_give_the_same_record(runs):
    (a,), (b,) = runs
    assert without_timings(a) == without_timings(b)
    assert json.dumps(without_timings(a), sort_keys=True) == json.dumps(without_timings(b), sort_keys=True)
