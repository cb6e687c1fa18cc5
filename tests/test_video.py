"""Video files: H.264 yuv420p with faststart, decoding back to the frames asked for."""

from __future__ import annotations

import cv2
import imageio_ffmpeg
import numpy as np
import pytest

from cell.config import CellConfig
from cell.video import (
    CellViewRenderer, FrameComposer, FrameLayout, VideoSettings, VideoWriter, bin_view_camera, heightmap_inset,
)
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


def test_layout_puts_the_overview_left_and_the_packing_bin_right():
    lay = FrameLayout.of(VideoSettings(width=640, height=480))
    assert lay.overview == (0, 0, 320, 480)
    assert lay.bin_view == (320, 0, 320, 240) and lay.panel == (320, 240, 320, 240)


def test_composer_pastes_heightmap_depth_and_text_and_keeps_frame_size():
    s = VideoSettings(width=640, height=480)
    comp = FrameComposer(s)
    hm_w = comp.heightmap_width((80, 52))
    assert hm_w == 320  # the right half's width, 4 px a cell: legible
    hm = np.zeros((52, 80), np.int32)
    hm_img = heightmap_inset(hm, 30, np.zeros((0, 6)), chosen=None, width=hm_w)
    assert hm_img.shape[0] >= s.height // 4  # at least a quarter of the frame's height
    comp.set_insets(np.full((48, 64), 1.0), np.full(hm_img.shape, 200, np.uint8))
    comp.lines = ("seed 0  item 7  buffer 0.7 cm per_side  noise nominal", "packed 6  utilization 31.2%")
    rendered = np.zeros((480, 640, 3), np.uint8)
    rendered[:, 320:] = 90  # the bin view; below it the heightmap panel replaces what was rendered
    frame = comp.compose(rendered)
    assert frame.shape == (480, 640, 3) and rendered.max() == 90  # the input is left alone
    hm_region = frame[480 - hm_img.shape[0]:, 320:]
    assert (hm_region[:-4] == 200).mean() > 0.95  # the heightmap fills the panel's width under its caption
    assert (frame[40:200, 420:620] == 90).all()  # the bin view stays clear
    lower_right = frame[380:470, 200:310]
    assert lower_right.max() > 0 and frame[300:360, 100:200].max() == 0  # depth: the overview's lower right
    assert (frame[:60, :320] == 255).any()  # the status, on the overview
    widths = [cv2.getTextSize(line, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)[0][0] for line in comp._status_lines(308, 0.5)]
    assert len(widths) == 3 and max(widths) <= 308  # the long line wraps to the overview's width


def test_bin_view_camera_sees_the_bin_x_right_y_up_tilted_in_from_minus_y():
    cfg = CellConfig()
    cam = bin_view_camera(cfg, aspect=4 / 3, fovy_deg=45.0)
    pos, forward, right, up = cam.axes()
    np.testing.assert_allclose(right, [1, 0, 0], atol=1e-9)
    assert up[1] > 0.9 and pos[1] < cfg.bins.packing.center_xy[1]  # image up is +y, seen from -y
    assert np.degrees(np.arccos(-forward[2])) == pytest.approx(20.0)
    b = cfg.bins.packing
    rim = cfg.bins.table_height + b.floor_thickness + b.inner_size[2]
    hx, hy = b.inner_size[0] / 2 + b.wall_thickness, b.inner_size[1] / 2 + b.wall_thickness
    corners = np.array([(b.center_xy[0] + sx * hx, b.center_xy[1] + sy * hy, rim) for sx in (-1, 1) for sy in (-1, 1)])
    v = corners - pos
    tan_v = np.tan(np.radians(22.5))
    across, along = np.abs(v @ right) / (4 / 3 * tan_v * (v @ forward)), np.abs(v @ up) / (tan_v * (v @ forward))
    assert across.max() <= 1 and along.max() <= 1  # the rim is in view ...
    assert max(across.max(), along.max()) > 0.9  # ... and fills it (to within the margin)


XML = """
<mujoco>
  <statistic extent="2.5" center="0 0 0.75"/>
  <visual><global offwidth="64" offheight="64"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.5 0.5 0.5 1"/>
    <geom name="in_bin" type="box" size="0.1 0.08 0.05" pos="0 -0.55 0.66" rgba="0.9 0.9 0.9 1"/>
    <geom name="far" type="box" size="0.1 0.08 0.05" pos="0 1.5 0.66" rgba="0.9 0.9 0.9 1"/>
    <camera name="overview" pos="1.4 -1.9 2.0" xyaxes="0.8 0.6 0 -0.28 0.37 0.89"/>
  </worldbody>
</mujoco>
"""


def test_renderer_draws_both_views_culls_the_bin_view_and_outlines_boxes():
    import mujoco

    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    s = VideoSettings(width=320, height=240)  # larger than the model's offscreen buffer: raised for it
    cam = bin_view_camera(CellConfig(), aspect=1.0 * 160 / 120, fovy_deg=float(model.vis.global_.fovy))
    ids = [model.geom(n).id for n in ("floor", "in_bin", "far")]
    frames = {}
    for outlined in (False, True):
        r = CellViewRenderer(model, s, cam, box_geoms=ids[1:] if outlined else ())
        try:
            assert r.in_bin_view(data)[ids].tolist() == [True, True, False]
            frames[outlined] = r.render(data).copy()
        finally:
            r.close()
    assert model.vis.global_.offwidth == 64  # the model is left as it was
    plain, edged = frames[False], frames[True]
    assert plain.shape == (240, 320, 3)
    assert plain[:, :160].std() > 5 and plain[:120, 160:].std() > 5  # both views drawn
    view = plain[:120, 160:].astype(int)
    assert (view.min(axis=2) > 200).mean() > 0.05  # the box in the bin is in the bin view
    dark = lambda img: (img[:120, 160:].max(axis=2) < 60).sum()  # noqa: E731
    assert dark(edged) > dark(plain) + 50  # its outline
