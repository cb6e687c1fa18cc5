"""Bad input to `run`, `sweep` and `video`: one line on stderr, exit 2, no traceback, and
earlier results in the output folder left exactly as they were."""

from __future__ import annotations

import pytest

from cli_helpers import cli_rejection

EARLIER = b'{"episode": 0, "key": "abc", "seed": 0}\n'


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    (d / "episodes.jsonl").write_bytes(EARLIER)
    (d / "sweep.csv").write_text("buffer_cm\n0\n")
    return d


def _untouched(out):
    assert sorted(p.name for p in out.iterdir()) == ["episodes.jsonl", "sweep.csv"]
    assert (out / "episodes.jsonl").read_bytes() == EARLIER


@pytest.mark.parametrize("extra,message", [
    (["--buffer-cm", "-0.5"], "buffer"),
    (["--buffer-cm", "50"], "buffer"),
    (["--buffer-cm", "nan"], "buffer"),
    (["--noise", "loud"], "noise profile"),
    (["--policy", "nope"], "unknown policy"),
    (["--policy", "bestfit", "--checkpoint", "missing.pt"], "checkpoint"),
    (["--policy", "gopt", "--checkpoint", "missing.safetensors"], "checkpoint"),
    (["--episodes", "0"], "episodes"),
    (["--max-items", "-3"], "--max-items"),
    (["--max-items", "0"], "--max-items"),
    (["--fps", "0"], "--fps"),  # checked without --video too
    (["--buffer-cm", "abc"], "a number of cm or adaptive"),
    (["--deliberate", "4,0,5"], "three positive integers"),
    (["--deliberate", "4,16"], "K,M,D"),
    (["--deliberate", "96,16,5"], "K x M"),
    (["--deliberate"], "a critic"),  # bestfit has none
])
def test_run_rejects_bad_input_and_keeps_earlier_results(out, capsys, extra, message):
    line = cli_rejection(["run", "--out", str(out), "--policy", "bestfit", *extra], capsys)
    assert message in line
    _untouched(out)


def test_run_rejects_unreadable_and_invalid_configs(tmp_path, out, capsys):
    assert "cannot read config" in cli_rejection(["run", "--out", str(out), "--config", str(tmp_path / "no.toml")], capsys)
    bad = tmp_path / "bad.toml"
    bad.write_text("[episode\nbuffer_cm = 1")
    assert "not valid TOML" in cli_rejection(["run", "--out", str(out), "--config", str(bad)], capsys)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[bins]\ngrid_cel = 0.01\n")
    assert "unknown config key" in cli_rejection(["run", "--out", str(out), "--config", str(unknown)], capsys)
    _untouched(out)


def test_unwritable_output_is_rejected_before_anything_runs(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    target = tmp_path / "afile" / "run"
    assert "output folder" in cli_rejection(["run", "--out", str(target), "--policy", "bestfit"], capsys)
    assert "output folder" in cli_rejection(
        ["sweep", "--buffers", "0", "--episodes", "1", "--out", str(target), "--policy", "bestfit"], capsys)
    assert (tmp_path / "afile").read_text() == ""


@pytest.mark.parametrize("extra,message", [
    (["--buffers", ""], "at least one value"),
    (["--buffers", ",,"], "at least one value"),
    (["--buffers", "0,-0.5"], "buffer"),
    (["--buffers", "0,70"], "buffer"),
    (["--buffers", "0,x"], "numbers"),
    (["--buffers", "0.7,0.7"], "twice"),
    (["--buffers", "0", "--noise", "none,loud"], "noise profile"),
    (["--buffers", "0", "--workers", "0"], "workers"),
    (["--buffers", "0", "--ray-address", "127.0.0.1:9"], "--backend ray"),
    (["--buffers", "0", "--deliberate", "x,y,z"], "three positive integers"),
])
def test_sweep_rejects_bad_input_and_keeps_earlier_results(out, capsys, extra, message):
    line = cli_rejection(["sweep", "--out", str(out), "--episodes", "2", "--policy", "bestfit", *extra], capsys)
    assert message in line
    _untouched(out)


def test_sweep_with_unreachable_ray_cluster_iscli_rejection(out, capsys):
    pytest.importorskip("ray")
    line = cli_rejection(["sweep", "--out", str(out), "--buffers", "0,0.7", "--episodes", "1", "--policy", "bestfit",
                      "--backend", "ray", "--ray-address", "127.0.0.1:9"], capsys)
    assert "cannot reach Ray cluster at 127.0.0.1:9" in line
    _untouched(out)


@pytest.mark.parametrize("extra,message", [
    (["--out", "rollout.avi"], ".mp4"),
    (["--size", "641", "480"], "even"),
    (["--fps", "0"], "fps"),
    (["--video-speed", "0"], "speed"),
])
def test_video_rejects_bad_input(tmp_path, capsys, monkeypatch, extra, message):
    monkeypatch.chdir(tmp_path)
    argv = ["video", "--out", "rollout.mp4", "--policy", "bestfit", *extra]
    assert message in cli_rejection(argv, capsys)
    assert list(tmp_path.iterdir()) == []
