"""`gopt-cell run --video` on a real (one-item) episode: one frame per `speed / fps`
simulated seconds plus a still second at the end, at the requested size."""

from __future__ import annotations

import imageio_ffmpeg
import pytest

from cell.cli import main
from cell.records import read_jsonl

pytestmark = pytest.mark.slow


def test_run_video_has_the_frames_of_the_simulated_time(tmp_path):
    config = tmp_path / "sparse.toml"
    config.write_text("[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n")
    fps, speed = 10, 5.0
    argv = ["run", "--episodes", "1", "--seed", "3", "--policy", "bestfit", "--noise", "none", "--max-items", "1",
            "--config", str(config), "--out", str(tmp_path / "out"), "--video", "--fps", str(fps),
            "--size", "192", "144", "--video-speed", str(speed)]
    assert main(argv) == 0
    (record,) = read_jsonl(tmp_path / "out" / "episodes.jsonl")
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "out" / "episode_seed3.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (192, 144) and meta["fps"] == pytest.approx(fps)
    frames = sum(1 for _ in reader)
    expected = int(record["sim_s"] / (speed / fps)) + 1 + fps  # frames at t = 0, T, 2T, ... then the still
    assert abs(frames - expected) <= 1, (frames, expected, record["sim_s"])
