"""`gopt-cell sweep` end to end on real (short) episodes: outputs, then a rerun that skips them."""

from __future__ import annotations

import csv
import json

import pytest

from cell.cli import main
from cell.code_identity import short_label
from cell.records import read_jsonl

pytestmark = pytest.mark.slow


def test_tiny_sweep_writes_jsonl_csv_png_md_and_a_rerun_skips_everything(tmp_path, capsys):
    config = tmp_path / "sparse.toml"
    config.write_text("[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n")
    out = tmp_path / "sweep"
    argv = ["sweep", "--buffers", "0,0.7", "--noise", "none", "--episodes", "1", "--seed", "3", "--max-items", "1",
            "--policy", "bestfit", "--workers", "1", "--config", str(config), "--out", str(out), "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["episodes"] == 2 and result["crashed"] == 0
    records = read_jsonl(out / "episodes.jsonl")
    assert sorted(r["buffer_cm"] for r in records) == [0.0, 0.7]
    assert all(r["items_packed"] == 1 and r["seed"] == 3 for r in records)
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [(r["buffer_cm"], r["noise"], r["episodes"]) for r in rows] == [("0", "none", "1"), ("0.7", "none", "1")]
    assert (out / "sweep.png").stat().st_size > 10_000
    table, measured = (out / "sweep.md").read_text().split("\n\n")
    table = table.splitlines()
    assert measured.startswith("Measured with the code at commit") and rows[0]["commit"] in measured
    assert rows[0]["commit"] == short_label(records[0]["commit"]) and records[0]["commit"]["version"]
    assert len(table) == 4 and [line.split(" | ")[:3] for line in table[2:]] == [["| bestfit", "none", "0"],
                                                                                  ["| bestfit", "none", "0.7"]]
    # the buffer shows in the plan: 7 mm more on every side is 2 cells more per footprint axis
    cells = {r["buffer_cm"]: r["items"][0]["cells"] for r in records}
    assert [b - a for a, b in zip(cells[0.0][:2], cells[0.7][:2])] in ([2, 2], [1, 2], [2, 1])
    before = (out / "episodes.jsonl").read_bytes()
    assert main(argv) == 0  # everything is recorded already: nothing runs, nothing is appended
    assert (out / "episodes.jsonl").read_bytes() == before
