"""Video files: H.264 yuv420p with faststart, decoding back to the frames asked for."""

from __future__ import annotations

import imageio_ffmpeg
import numpy as np
import pytest

from cell.video import FrameComposer, VideoSettings, VideoWriter, heightmap_inset
from policy.errors import InputError


def _frames(n, w, h):
    for i in range(n):
        frame = np.zeros((h, w, 3), np.uint8)
        frame[:, : (i + 1) * w // n] = (200, 120, 40)  # a bar that grows: frames differ
        yield frame


@pytest.mark.parametrize("w,h,fps,n", [(320, 240, 30.0, 24), (640, 480, 12.5, 10)])
def test_video_decodes_with_requested_frames_size_and_codec(tmp_path, w, h, fps, n):
    path = tmp_path / "rollout.mp4"
    with VideoWriter(path, VideoSettings(fps=fps, width=w, height=h)) as writer:
        for frame in _frames(n, w, h):
            writer.write(frame)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rollout.mp4"]
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    assert "h264" in meta["codec"] and meta["pix_fmt"].startswith("yuv420p")
    assert tuple(meta["size"]) == (w, h) and meta["fps"] == pytest.approx(fps, rel=1e-3)
    decoded = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]
    assert len(decoded) == n
    # the last frame's bar covers the whole width, the first only 1/n of it
    assert decoded[-1][:, -4:].mean() > 60 and decoded[0][:, -4:].mean() < 20
    data = path.read_bytes()
    assert data.find(b"moov") < data.find(b"mdat")  # +faststart: the index comes first


def test_interrupted_video_leaves_no_file(tmp_path):
    path = tmp_path / "rollout.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(path, VideoSettings(width=64, height=64)) as writer:
            writer.write(np.zeros((64, 64, 3), np.uint8))
            raise RuntimeError("episode crashed")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kw", [{"width": 641}, {"height": 0}, {"fps": 0.0}, {"fps": 500.0}])
def test_bad_video_settings_are_input_errors(kw):
    with pytest.raises(InputError):
        VideoSettings(**kw)


def test_heightmap_inset_draws_x_right_y_up_and_the_chosen_placement():
    hm = np.zeros((20, 10), np.int32)
    hm[15:, :] = 9  # high along the +x end
    img = heightmap_inset(hm, 10, np.zeros((0, 6)), chosen=(0, 0, 5, 5), width=200)
    assert img.shape == (100, 200, 3)
    left, right = img[40:60, 10:50].mean(), img[40:60, 160:190].mean()
    assert right > left + 30  # +x is to the right: the high end is bright (viridis yellow)
    r, g, b = (img[..., i].astype(int) for i in range(3))
    red = (r - np.maximum(g, b)) > 80  # viridis has no such colour
    assert red[60:95, 5:45].mean() > 0.5  # (x, y) = (0..5, 0..5) is bottom-left: y goes up
    assert red[5:45, 5:45].mean() < 0.05 and red[:, 100:].mean() < 0.01


def test_composer_pastes_insets_on_the_right_and_keeps_frame_size():
    s = VideoSettings(width=320, height=240)
    comp = FrameComposer(s)
    comp.set_insets(np.full((48, 64), 1.0), np.full((40, comp.inset_width, 3), 255, np.uint8))
    comp.lines = ("item 1",)
    frame = comp.compose(np.zeros((240, 320, 3), np.uint8))
    assert frame.shape == (240, 320, 3)
    assert frame[:, : 320 - comp.inset_width - 8].max() > 0  # the text overlay
    assert frame[200:, 320 - comp.inset_width:].max() == 0  # below the insets: untouched
