"""The JSONL record, its crash-safe appender, atomic outputs and the run summary."""

from __future__ import annotations

import json

import pytest

from cell.records import (
    EpisodeRecord, Failure, JsonlAppender, Stat, check_out_dir, read_jsonl,
    summarize, without_timings,
)
from cell.sweep_report import (
    bootstrap_mean_interval,
    episode_end,
    markdown_table,
    sweep_rows,
    wilson_interval,
    write_csv,
    write_plot,
)
from policy.errors import InputError

SPEC_KEYS = {
    "episode", "seed", "policy", "buffer_cm", "noise", "items_packed", "utilization", "success",
    "failures", "placement_error_mm", "dim_error_mm", "heightmap_error_mm", "wall_s", "sim_s",
}


def _record(seed, success=True, uti=0.6, items=10, wall=5.0, placement=(1.0, 3.0), kind=None, noise="none", buffer=0.7):
    return EpisodeRecord(
        episode=seed, seed=seed, policy="bestfit", buffer_cm=buffer, noise=noise, items_packed=items,
        utilization=uti, success=success, failures=[Failure(2, kind, "x")] if kind else [],
        placement_error_mm=Stat.of(placement), wall_s=wall, sim_s=2 * wall,
    ).to_dict()


def test_record_has_the_spec_fields_with_their_shapes():
    r = _record(3, kind="toppled")
    assert SPEC_KEYS <= set(r)
    assert r["failures"] == [{"item": 2, "kind": "toppled", "detail": "x"}]
    assert r["placement_error_mm"] == {"mean": 2.0, "max": 3.0}
    assert r["dim_error_mm"] == {"mean": None, "max": None}
    json.dumps(r, allow_nan=False)
    with pytest.raises(ValueError):
        Failure(0, "exploded", "")


def test_summary_is_hand_checkable():
    records = [_record(0, uti=0.6, items=10, wall=4.0), _record(1, success=False, uti=0.5, items=6, wall=4.0,
                                                                placement=(3.0, 5.0), kind="collision")]
    s = summarize(records)
    assert s["episodes"] == 2 and s["success_rate"] == 0.5
    assert s["utilization_mean"] == pytest.approx(0.55) and s["utilization_success_mean"] == pytest.approx(0.6)
    assert s["items_packed_mean"] == 8 and s["placement_error_mm_mean"] == pytest.approx(3.0)
    assert s["wall_s_per_item"] == pytest.approx(0.5) and s["sim_s_per_item"] == pytest.approx(1.0)
    assert s["failures"]["collision"] == 1 and s["failures"]["toppled"] == 0


def test_appender_keeps_whole_lines_and_cuts_a_torn_tail(tmp_path):
    path = tmp_path / "episodes.jsonl"
    with JsonlAppender(path) as out:
        out.append(_record(0))
        out.append(_record(1))
    with open(path, "ab") as f:  # what a machine dying mid-write could leave
        f.write(b'{"episode": 2, "se')
    assert [r["seed"] for r in read_jsonl(path)] == [0, 1]
    intact = path.read_bytes()[: path.read_bytes().rfind(b"\n") + 1]
    with JsonlAppender(path) as out:
        out.append(_record(3))
    data = path.read_bytes()
    assert data.startswith(intact) and [r["seed"] for r in read_jsonl(path)] == [0, 1, 3]
    assert all(json.loads(line) for line in data.splitlines())


def test_timings_are_the_only_fields_dropped_for_determinism():
    a, b = _record(0), _record(0)
    b["wall_s"], b["decision_ms"] = 9.0, 3.5
    assert a != b and without_timings(a) == without_timings(b)
    b["sim_s"] += 0.002
    assert without_timings(a) != without_timings(b)


def test_out_dir_check_refuses_a_path_under_a_file(tmp_path):
    (tmp_path / "afile").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        check_out_dir(tmp_path / "afile" / "out")
    assert check_out_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()


def test_intervals_match_hand_values():
    lo, hi = wilson_interval(0, 20)  # the "rule of three"-like Wilson bound for 0/20
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-3)
    lo, hi = wilson_interval(10, 20)
    assert lo == pytest.approx(0.2993, abs=1e-3) and hi == pytest.approx(0.7007, abs=1e-3)
    assert bootstrap_mean_interval([0.5] * 5) == (0.5, 0.5)
    lo, hi = bootstrap_mean_interval([0.4, 0.6] * 10)
    assert lo < 0.5 < hi


def test_sweep_rows_csv_and_plot(tmp_path):
    records = [_record(s, noise=n, buffer=b, success=(b > 0 or s % 2 == 0), uti=0.6 + 0.1 * (b == 0),
                       kind=None if (b > 0 or s % 2 == 0) else "collision")
               for n in ("nominal", "high") for b in (0.0, 0.7) for s in range(4)]
    rows = sweep_rows(records)
    assert [(r["noise"], r["buffer_cm"]) for r in rows] == [("high", 0.0), ("high", 0.7), ("nominal", 0.0), ("nominal", 0.7)]
    zero = rows[0]
    assert zero["episodes"] == 4 and zero["success_rate"] == 0.5 and zero["failures_collision"] == 2
    assert zero["utilization_success_mean"] == pytest.approx(0.7)
    assert rows[1]["failure_rate"] == 0.0 and rows[1]["failures_collision"] == 0
    write_csv(rows, tmp_path / "sweep.csv")
    write_plot(rows, tmp_path / "sweep.png")
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("policy,buffer,buffer_cm,buffer_mode,per_side_cm,noise,episodes,")
    assert (tmp_path / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.csv", "sweep.png"]


def _ended(seed, kind, detail, end_reason="failure"):
    r = _record(seed, success=False, noise="high", buffer=0.0, kind=kind)
    if kind:
        r["failures"][0]["detail"] = detail
    r["end_reason"] = end_reason
    return r


def test_the_first_failure_decides_how_an_episode_ended():
    assert episode_end(_record(0)) is None
    cases = [
        (("collision", "carried box pressed against packing_bin/wall_left with 275 N"), ("placement", "wall collision")),
        (("collision", "carried box pressed against box_09 with 616 N"), ("placement", "placed-box collision")),
        (("collision", "carried box pressed against packing_bin/floor with 45 N"), ("placement", "floor collision")),
        (("toppled", "tilted 31.3 deg"), ("placement", "toppled")),
        (("dropped", "pick: box 13: suction moment 2.09 N m > 2.00 N m"), ("pick", "dropped in the pick")),
        (("dropped", "box 20 left the source bin without the cup and fell outside the bins"),
         ("pick", "dropped (a box off the heap)")),
        (("dropped", "box 19: suction moment 3.10 N m > 2.00 N m"), ("pick", "dropped while carried")),
        (("dropped", "box 4 let go touching nothing: it fell 78 mm"), ("pick", "let go over the pile")),
        (("ik", "put back: no solution"), ("pick", "ik putting a box back")),
        (("ik", "place: no solution"), ("placement", "ik")),
    ]
    for (kind, detail), expected in cases:
        assert episode_end(_ended(1, kind, detail)) == expected, detail
    assert episode_end(_ended(2, None, "", end_reason="unpickable")) == ("pick", "unpickable")
    # a later failure does not change the verdict
    r = _ended(3, "dropped", "pick: box 1: suction moment 2.5 N m > 2.00 N m")
    r["failures"].append({"item": 3, "kind": "collision", "detail": "carried box pressed against box_02 with 90 N"})
    assert episode_end(r) == ("pick", "dropped in the pick")


def test_markdown_table_counts_each_end_once_per_episode():
    records = [
        _record(0, noise="high", buffer=0.0, uti=0.5),
        _ended(1, "collision", "carried box pressed against packing_bin/wall_front with 300 N"),
        _ended(2, "collision", "carried box pressed against packing_bin/wall_left with 200 N"),
        _ended(3, "toppled", "tilted 40.0 deg"),
        _ended(4, None, "", end_reason="unpickable"),
        _record(0, noise="nominal", buffer=0.0, uti=0.6, placement=(1.0, 4.04)),
    ]
    lines = markdown_table(sweep_rows(records), records).splitlines()
    assert len(lines) == 4 and lines[0].startswith("| policy | noise | buffer (cm) | successes")
    # the execution columns: no carrying move was counted (-), 10 s simulated over 10 boxes
    assert lines[2] == ("| bestfit | nominal | 0 | 1/1 | 60.0% (60.0-60.0) | 60.0% | 10.0 | 0 | 0 | 2.52 / 4.0 | 0 | 0 "
                        "| 0.0% | 0 | 0.0 / - | 1.0 |")
    assert lines[3] == ("| bestfit | high | 0 | 1/5 | 50.0% (50.0-50.0) | 58.0% | 10.0 | 3 (wall collision x2, toppled) "
                        "| unpickable | 2.00 / 3.0 | 0 | 0 | 0.0% | 0 | 0.0 / - | 1.0 |")


def test_an_adaptive_row_is_its_own_after_the_fixed_ones_with_its_mean_clearance(tmp_path):
    """`adaptive` records (buffer_cm 0) do not join the fixed 0 cm row; the row says how much the
    clearance added per side on average (a fixed per_side row: its buffer)."""
    def packed(record, grown_mm):
        record["items"] = [{"measured_mm": [100.0, 60.0, 50.0], "planned_mm": [100.0 + 2 * g, 60.0 + 2 * g]}
                           for g in grown_mm]
        return record

    fixed = [packed(_record(s, buffer=0.7), [7.0]) for s in range(2)]
    zero = [packed(_record(s, buffer=0.0), [0.0]) for s in range(2)]
    adaptive = [packed(dict(_record(s, buffer=0.0, uti=0.65), buffer_mode="adaptive"), [1.0, 2.0]) for s in range(2)]
    rows = sweep_rows(adaptive + fixed + zero)
    assert [(r["buffer"], r["episodes"]) for r in rows] == [("0", 2), ("0.7", 2), ("adaptive", 2)]
    assert [r["per_side_cm"] for r in rows] == pytest.approx([0.0, 0.7, 0.15])
    write_plot(rows, tmp_path / "sweep.png")
    assert "| bestfit | none | adaptive | 2/2 |" in markdown_table(rows, adaptive + fixed + zero)


def test_intervals_do_not_depend_on_the_order_records_arrive_in():
    values = [0.41, 0.47, 0.39, 0.52, 0.44, 0.5, 0.36]
    assert bootstrap_mean_interval(values) == bootstrap_mean_interval(values[::-1])


def test_a_record_names_every_cell_parameter_set_away_from_the_default():
    from dataclasses import replace

    from cell.config import CellConfig
    from cell.episode_config import EpisodeConfig
    from cell.records import provenance

    assert provenance(CellConfig(), EpisodeConfig(), "")["config_changes"] == {}
    base = CellConfig()
    cell = replace(base, pile=replace(base.pile, mass_spread=0.1),
                   robot=replace(base.robot, ft_sensor=replace(base.robot.ft_sensor, latency_s=0.008)))
    assert provenance(cell, EpisodeConfig(), "")["config_changes"] == {"pile.mass_spread": 0.1,
                                                                        "robot.ft_sensor.latency_s": 0.008}
    paper = provenance(CellConfig.from_preset("paper"), EpisodeConfig(), "")
    assert paper["cell_preset"] == "paper" and paper["config_changes"]


def test_sweep_rows_carry_the_execution_metrics_and_the_false_no_fits():
    """Hand-worked: 2 episodes, 10 + 5 boxes placed, 1 collapse; 20 carrying moves, 2 dangerous;
    a TCP path of 30 m and 75 s simulated over the 15 boxes; one no_fit end that fitted the truth."""
    a, b = _record(0, items=10, wall=25.0), _record(1, items=5, wall=12.5)
    a.update(collapsed=1, carrying_moves=12, dangerous_ops=2, trajectory_m=20.0, decision_ms=10.0,
             false_no_fit=True, planned_utilization=0.7)
    b.update(collapsed=0, carrying_moves=8, dangerous_ops=0, trajectory_m=10.0, decision_ms=20.0,
             false_no_fit=False, planned_utilization=0.5)
    row = sweep_rows([a, b])[0]
    assert row["collapsed_pct"] == pytest.approx(100 / 15) and row["dangerous_ops_pct"] == pytest.approx(10.0)
    assert row["trajectory_m_per_box"] == pytest.approx(2.0) and row["cycle_s"] == pytest.approx(5.0)
    assert row["decision_ms_mean"] == pytest.approx(15.0) and row["false_no_fit"] == 1
    assert row["planned_utilization_success_mean"] == pytest.approx(0.6)
