"""Rollout videos: H.264 (yuv420p, +faststart) mp4 that browsers play, via imageio-ffmpeg.

A frame has the overview camera on its left half and the packing bin on its right: on
top the bin seen from above (tilted from beyond the wall away from the arm, so the boxes'
sides show; every box outlined), under it the measured heightmap with the EMS candidates
(outlines) and the chosen placement (filled). The packing camera's depth image is an
inset in the overview's lower right corner, the status (item count, utilization, failures) a
text overlay on its top. Both views are rendered into one frame buffer in one GL context;
the insets change once per item, so they are drawn once per item and only pasted per
frame: a frame costs two RGB renders, one paste and one encode.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from policy.bounds import Interval
from policy.errors import InputError
from policy.files import atomic_output, remove_stale_partials

FONT = cv2.FONT_HERSHEY_SIMPLEX
# what VideoSettings takes; the video flags declare the same ranges (cell.commands.episode_args)
FPS_RANGE, SPEED_RANGE, PIXELS_RANGE = Interval("[1, 120]"), Interval("[0.1, 100]"), Interval("[64, 3840]")


@dataclass(frozen=True)
class VideoSettings:
    fps: float = 30.0
    width: int = 640
    height: int = 480
    speed: float = 4.0  # simulated seconds per second of video (an episode is minutes long)

    def __post_init__(self) -> None:
        if self.fps not in FPS_RANGE:
            raise InputError(f"video fps must be in {FPS_RANGE.text}, got {self.fps:g}")
        if self.speed not in SPEED_RANGE:
            raise InputError(f"video speed must be in {SPEED_RANGE.text} x real time, got {self.speed:g}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if v not in PIXELS_RANGE or v % 2:
                raise InputError(f"video {name} must be an even number of pixels in {PIXELS_RANGE.text}, got {v}")


class VideoWriter:
    """Frames in, an mp4 out; the file appears under its name only once it is complete."""

    def __init__(self, path: str | Path, settings: VideoSettings) -> None:
        import imageio_ffmpeg

        self.settings = settings
        self.frames = 0
        for stale in remove_stale_partials(Path(path).parent, ".mp4"):
            print(f"gopt-cell: removed {stale}, the partial video of a run that was killed", file=sys.stderr)
        self._atomic = atomic_output(path)
        tmp = self._atomic.__enter__()
        self._gen = imageio_ffmpeg.write_frames(
            str(tmp), (settings.width, settings.height), fps=settings.fps, codec="libx264",
            pix_fmt_in="rgb24", pix_fmt_out="yuv420p", quality=None, macro_block_size=2,
            output_params=["-crf", "23", "-preset", "veryfast", "-threads", "1", "-movflags", "+faststart"],
        )
        self._gen.send(None)

    def write(self, frame: np.ndarray) -> None:
        s = self.settings
        if frame.shape != (s.height, s.width, 3) or frame.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 {(s.height, s.width, 3)}, got {frame.dtype} {frame.shape}")
        self._gen.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self, ok: bool = True) -> None:
        """Finish the file (ok) or throw it away (not ok: an interrupted episode)."""
        if self._gen is None:
            return
        self._gen.close()
        self._gen = None
        if ok:
            self._atomic.__exit__(None, None, None)
        else:
            self._atomic.__exit__(RuntimeError, RuntimeError("aborted"), None)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        self.close(ok=exc_type is None)


Rect = tuple[int, int, int, int]  # x, y, width, height in pixels, from the frame's top-left corner


@dataclass(frozen=True)
class FrameLayout:
    """Where a frame's parts go: the overview on the left half, the packing bin on the right
    (seen from above on top, its measured heightmap under it)."""

    overview: Rect
    bin_view: Rect
    panel: Rect  # the heightmap with its caption

    @classmethod
    def of(cls, settings: VideoSettings) -> "FrameLayout":
        w, h = settings.width, settings.height
        left, top = w // 2, h // 2
        return cls(overview=(0, 0, left, h), bin_view=(left, 0, w - left, top), panel=(left, top, w - left, h - top))


def depth_inset(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Depth (m, 0 or non-finite = missing) as a colour image; near is warm, missing is black."""
    valid = np.isfinite(depth) & (depth > 0)
    img = np.zeros(depth.shape, np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        img[valid] = np.clip(255 * (hi - depth[valid]) / max(hi - lo, 1e-6), 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(img, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[~valid] = 0
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def heightmap_inset(
    heightmap: np.ndarray, bin_height: int, ems_raw: np.ndarray, chosen: tuple[int, int, int, int] | None,
    width: int,
) -> np.ndarray:
    """The heightmap seen from above, x to the right and y up, with EMS outlines and the plan.

    `ems_raw` rows are [x1, y1, z, x2, y2, H] in cells; `chosen` is (x, y, l, w) in cells.
    """
    L, W = heightmap.shape
    scale = width / L
    height = max(2, int(round(W * scale)))
    grey = np.clip(255 * heightmap.T[::-1] / max(bin_height, 1), 0, 255).astype(np.uint8)
    img = cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    img = cv2.resize(img, (width, height), interpolation=cv2.INTER_NEAREST)

    def corners(x1: float, y1: float, x2: float, y2: float) -> tuple[tuple[int, int], tuple[int, int]]:
        return (int(x1 * scale), int(height - y2 * scale)), (int(x2 * scale) - 1, int(height - y1 * scale) - 1)

    for x1, y1, _, x2, y2, _ in np.asarray(ems_raw).reshape(-1, 6):
        if x2 > x1 and y2 > y1:
            cv2.rectangle(img, *corners(x1, y1, x2, y2), (255, 255, 255), 1)
    if chosen is not None:
        x, y, l, w = chosen
        p1, p2 = corners(x, y, x + l, y + w)
        fill = img.copy()
        cv2.rectangle(fill, p1, p2, (255, 40, 40), -1)
        img = cv2.addWeighted(fill, 0.5, img, 0.5, 0)
        cv2.rectangle(img, p1, p2, (255, 40, 40), 2)
    return img


PANEL_RGB = (24, 26, 30)  # the heightmap panel's background
HEIGHTMAP_CAPTION = "measured heightmap   EMS: white   plan: red"


class FrameComposer:
    """Pastes the current insets, captions and status text onto rendered frames (`FrameLayout`)."""

    def __init__(self, settings: VideoSettings) -> None:
        self.settings = settings
        self.layout = FrameLayout.of(settings)
        self.text_scale = settings.height / 480
        self.line_step = max(8, int(round(20 * self.text_scale)))  # a text line's height in pixels
        self.depth_width = max(16, int(0.35 * self.layout.overview[2]) // 2 * 2)
        self._depth: np.ndarray | None = None
        self._panel = self._blank_panel()
        self.lines: Sequence[str] = ()
        self._wrapped: tuple[tuple[Any, ...], list[str]] = ((), [])  # (lines, width, scale) -> wrapped

    def _text(self, img: np.ndarray, text: str, org: tuple[int, int], scale: float) -> None:
        cv2.putText(img, text, org, FONT, scale * self.text_scale, (255, 255, 255), 1, cv2.LINE_AA)

    def _fit_scale(self, text: str, width: int, scale: float) -> float:
        """`scale`, or smaller where the text would be wider than `width`."""
        w = cv2.getTextSize(text, FONT, scale * self.text_scale, 1)[0][0]
        return scale * min(1.0, width / max(w, 1))

    def _blank_panel(self) -> np.ndarray:
        _, _, w, h = self.layout.panel
        panel = np.empty((h, w, 3), np.uint8)
        panel[:] = PANEL_RGB
        self._text(panel, HEIGHTMAP_CAPTION, (6, int(0.75 * self.line_step)),
                   self._fit_scale(HEIGHTMAP_CAPTION, w - 12, 0.42))
        return panel

    def heightmap_width(self, grid: tuple[int, int]) -> int:
        """The heightmap inset's width for an L x W grid: the panel's width, or less where that
        would not fit under its caption."""
        L, W = grid
        _, _, w, h = self.layout.panel
        return max(2, min(w, int((h - self.line_step) * L / max(W, 1))))

    def set_insets(self, depth: np.ndarray, heightmap_img: np.ndarray) -> None:
        w = self.depth_width
        h = max(2, int(round(depth.shape[0] * w / depth.shape[1])))
        self._depth = depth_inset(depth, (w, h))
        panel = self._blank_panel()
        ph, pw = panel.shape[:2]
        hm = heightmap_img[: ph - self.line_step, :pw]
        x0 = (pw - hm.shape[1]) // 2
        panel[self.line_step:self.line_step + hm.shape[0], x0:x0 + hm.shape[1]] = hm
        self._panel = panel

    def _status_lines(self, width: int, scale: float) -> list[str]:
        """The status lines, wrapped at their double spaces (then single ones) to `width`."""
        key = (tuple(self.lines), width, scale)
        if self._wrapped[0] == key:
            return self._wrapped[1]
        fits = lambda s: cv2.getTextSize(s, FONT, scale, 1)[0][0] <= width  # noqa: E731
        out: list[str] = []
        for line in self.lines:
            for sep in ("  ", " "):
                if fits(line) or sep not in line:
                    break
                parts, line = line.split(sep), ""
                for part in parts:
                    if line and not fits(line + sep + part):
                        out.append(line)
                        line = part
                    else:
                        line = line + sep + part if line else part
            out.append(line)
        self._wrapped = (key, out)
        return out

    def compose(self, rendered: np.ndarray) -> np.ndarray:
        """The frame: `rendered` (both views in their places) with the insets and text on top."""
        frame = rendered.copy()
        px, py, pw, ph = self.layout.panel
        frame[py:py + ph, px:px + pw] = self._panel
        ox, oy, ow, oh = self.layout.overview
        margin = max(2, int(4 * self.text_scale))
        if self._depth is not None:
            dh, dw = self._depth.shape[:2]
            y0 = oy + oh - dh - margin
            x0 = ox + ow - dw - margin
            if y0 >= oy + self.line_step and x0 >= ox:
                frame[y0:y0 + dh, x0:x0 + dw] = self._depth
                self._text(frame, "depth", (x0 + 3, y0 + int(0.6 * self.line_step)), 0.4)
        bx, by, bw, _ = self.layout.bin_view
        label = frame[by:by + self.line_step, bx:bx + int(96 * self.text_scale)]
        label[:] = label // 3
        self._text(frame, "packing bin", (bx + 6, by + int(0.7 * self.line_step)), 0.42)
        if self.lines:
            scale = 0.5 * self.text_scale
            lines = self._status_lines(ow - 12, scale)
            width = max(cv2.getTextSize(line, FONT, scale, 1)[0][0] for line in lines)
            panel = frame[oy:oy + self.line_step * len(lines) + self.line_step // 2, ox:ox + min(width + 12, ow)]
            panel[:] = panel // 3  # darkened backdrop: the text reads on any scene
            for i, line in enumerate(lines):
                self._text(frame, line, (ox + 6, oy + self.line_step * (i + 1)), 0.5)
        return frame


@dataclass(frozen=True)
class FreeCamera:
    """A look-at camera MuJoCo places itself (mjCAMERA_FREE): no camera in the model needed."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth_deg: float
    elevation_deg: float

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, forward, right and up of the camera in the world."""
        az, el = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        right = np.array([np.sin(az), -np.cos(az), 0.0])
        up = np.cross(right, forward)
        return np.asarray(self.lookat) - self.distance * forward, forward, right, up


BIN_VIEW_TILT_DEG = 20.0  # from straight down: the boxes' sides show, the near wall hides little


def bin_view_camera(config: Any, aspect: float, fovy_deg: float, margin: float = 0.04) -> FreeCamera:
    """A camera over the packing bin of `config` (a CellConfig), tilted in from beyond the wall
    at -y (the arm works from +y), image x along the bin's x and y up as in the heightmap
    inset, as near as it can be with the bin's rim and inner floor in view."""
    b = config.bins.packing
    (cx, cy), (L, W, H) = b.center_xy, b.inner_size
    t = b.wall_thickness
    z0 = config.bins.table_height + b.floor_thickness
    z1 = z0 + H
    corners = np.array([(cx + sx * (L / 2 + t * rim), cy + sy * (W / 2 + t * rim), z)
                        for sx in (-1, 1) for sy in (-1, 1) for rim, z in ((0, z0), (1, z1))])
    tan_v = np.tan(np.deg2rad(fovy_deg) / 2) * (1 - margin)
    tan_h = tan_v * aspect
    lookat = (cx, cy, (z0 + z1) / 2)

    def camera(d: float) -> FreeCamera:
        return FreeCamera(lookat, d, 90.0, -(90.0 - BIN_VIEW_TILT_DEG))

    def fits(d: float) -> bool:
        pos, forward, right, up = camera(d).axes()
        v = corners - pos
        z = v @ forward
        return bool(np.all(z > 0) and np.all(np.abs(v @ right) <= tan_h * z) and np.all(np.abs(v @ up) <= tan_v * z))

    near, far = 0.05, 20.0
    for _ in range(40):
        mid = (near + far) / 2
        near, far = (near, mid) if fits(mid) else (mid, far)
    return camera(far)


def frame_bin_camera(model: Any, config: Any, settings: VideoSettings) -> FreeCamera:
    """`bin_view_camera` for the bin view of a frame of `settings`."""
    _, _, w, h = FrameLayout.of(settings).bin_view
    return bin_view_camera(config, w / h, float(model.vis.global_.fovy))


BOX_EDGE_RGBA = (0.16, 0.11, 0.06, 1.0)  # the dark outline drawn along every box's edges


class CellViewRenderer:
    """The frame's two views, rendered into one offscreen buffer (one GL context, a viewport
    each, one read back): the model's overview camera and the packing bin from above.

    Video only, so without the costly extras: on llvmpipe (software GL) 4x multisampling,
    shadows and reflections cost about 3x the plain render at 640 x 480 and are switched
    off here. The arm's meshes (120 k triangles) are most of what remains of a render, so
    the bin view draws only what may lie in its view (mostly no arm). Every box (`box_geoms`,
    box geoms) gets dark outlines: boxes of one cardboard look side by side, seen from above,
    still read as separate boxes.
    """

    def __init__(self, model: Any, settings: VideoSettings, bin_camera: FreeCamera,
                 overview: str = "overview", box_geoms: Sequence[int] = ()) -> None:
        import mujoco

        self._mj, self.model, self.settings = mujoco, model, settings
        self._gl: Any = None
        self._con: Any = None
        layout = FrameLayout.of(settings)
        w, h = settings.width, settings.height
        g, q = model.vis.global_, model.vis.quality
        saved = q.offsamples, g.offwidth, g.offheight
        q.offsamples, g.offwidth, g.offheight = 0, max(g.offwidth, w), max(g.offheight, h)  # read once, here
        try:
            self._gl = mujoco.GLContext(w, h)
            self._gl.make_current()
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            q.offsamples, g.offwidth, g.offheight = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._option = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._rgb = np.empty((h, w, 3), np.uint8)
        self._full = mujoco.MjrRect(0, 0, w, h)
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, overview)
        if cam_id < 0:
            raise InputError(f"no camera named {overview!r} in the scene")
        over = mujoco.MjvCamera()
        over.type, over.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, cam_id
        top = mujoco.MjvCamera()
        top.type = mujoco.mjtCamera.mjCAMERA_FREE
        top.lookat[:], top.distance = bin_camera.lookat, bin_camera.distance
        top.azimuth, top.elevation = bin_camera.azimuth_deg, bin_camera.elevation_deg
        self._box_geoms = np.asarray(box_geoms, int)
        self._edges = np.array(BOX_EDGE_RGBA, np.float32)
        self._views = []
        for camera, (x, y, vw, vh) in ((over, layout.overview), (top, layout.bin_view)):
            scene = mujoco.MjvScene(model, maxgeom=model.ngeom + len(self._box_geoms) + 500)
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            self._views.append((camera, scene, mujoco.MjrRect(x, h - y - vh, vw, vh)))  # GL's y goes up
        self._views[1][1].flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False  # it looks down: no sky in view
        # the bin view's frustum as planes n . p <= c (a geom whose bounding sphere lies wholly
        # outside one of them is not drawn)
        pos, forward, right, up = bin_camera.axes()
        tan_v = np.tan(np.deg2rad(model.vis.global_.fovy) / 2)
        tan_h = tan_v * layout.bin_view[2] / layout.bin_view[3]
        normals = np.array([right - tan_h * forward, -right - tan_h * forward, up - tan_v * forward,
                            -up - tan_v * forward, -forward])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        self._planes = normals, normals @ pos

    def in_bin_view(self, data: Any) -> np.ndarray:
        """Whether each geom of the model may be in the bin view: its bounding sphere is not
        wholly outside the view's frustum (planes, which have none, always are)."""
        normals, offsets = self._planes
        radius = self.model.geom_rbound
        return ~(((data.geom_xpos @ normals.T - offsets) > radius[:, None]).any(axis=1) & (radius > 0))

    def _cull(self, data: Any, scene: Any) -> np.ndarray:
        """Hide the scene's geoms that are out of the bin view; `in_bin_view`."""
        mj = self._mj
        visible = self.in_bin_view(data)
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == mj.mjtObj.mjOBJ_GEOM and not visible[g.objid]:
                g.type = mj.mjtGeom.mjGEOM_NONE
        return visible

    def _outline_boxes(self, data: Any, scene: Any, visible: np.ndarray | None) -> None:
        mj = self._mj
        for g in self._box_geoms:
            if (visible is not None and not visible[g]) or scene.ngeom >= scene.maxgeom:
                continue
            mj.mjv_initGeom(scene.geoms[scene.ngeom], mj.mjtGeom.mjGEOM_LINEBOX, self.model.geom_size[g] + 5e-4,
                            data.geom_xpos[g], data.geom_xmat[g], self._edges)
            scene.ngeom += 1

    def render(self, data: Any) -> np.ndarray:
        """Both views of the current state in one frame (elsewhere: whatever the buffer held)."""
        mj = self._mj
        self._gl.make_current()
        for i, (camera, scene, rect) in enumerate(self._views):
            mj.mjv_updateScene(self.model, data, self._option, self._pert, camera, mj.mjtCatBit.mjCAT_ALL, scene)
            self._outline_boxes(data, scene, self._cull(data, scene) if i == 1 else None)
            mj.mjr_render(rect, scene, self._con)
        mj.mjr_readPixels(self._rgb, None, self._full, self._con)
        return self._rgb[::-1]

    def close(self) -> None:
        if self._con is not None:
            with self._gl.as_current():
                self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


@dataclass(frozen=True)
class VideoOutput:
    """Where an episode's video goes and how it looks."""

    path: Path
    settings: VideoSettings = VideoSettings()


class CellFrames:
    """The video's frame of the cell now (`frame()`): both views composed with the text overlay
    (`composer.lines`) and the plan's insets (`set_plan`); what `render()` of the env returns."""

    def __init__(self, cell: Any, settings: VideoSettings, camera: str = "overview") -> None:
        self.cell, self.data, self.settings = cell, cell.data, settings
        self.composer = FrameComposer(settings)
        bin_camera = frame_bin_camera(cell.model, cell.config, settings)
        self._renderer = CellViewRenderer(cell.model, settings, bin_camera, overview=camera, box_geoms=cell.box_geoms)

    def set_plan(self, depth: np.ndarray, heightmap: np.ndarray, bin_height: int, ems_raw: np.ndarray,
                 chosen: tuple[int, int, int, int] | None) -> None:
        width = self.composer.heightmap_width(heightmap.shape)
        inset = heightmap_inset(heightmap, bin_height, ems_raw, chosen, width)
        self.composer.set_insets(depth, inset)

    def frame(self) -> np.ndarray:
        return self.composer.compose(self._renderer.render(self.data))

    def close(self) -> None:
        self._renderer.close()


class EpisodeRecorder(CellFrames):
    """Films an episode while physics runs: one frame every `speed / fps` simulated s.

    The cell steps physics inside its own motion code, so frames are taken from its
    per-step hook (`Cell.on_step`), attached only while recording.
    """

    def __init__(self, cell: Any, output: VideoOutput, camera: str = "overview") -> None:
        super().__init__(cell, output.settings, camera)
        self._writer = VideoWriter(output.path, output.settings)
        self._period = output.settings.speed / output.settings.fps
        self._next = float(cell.data.time)

    @property
    def frames(self) -> int:
        return self._writer.frames

    def capture(self) -> None:
        """One frame now (also used for stills between motions)."""
        self._writer.write(self.frame())

    def _on_step(self) -> None:
        if self.data.time + 1e-9 >= self._next:
            self._next += self._period
            self.capture()

    def __enter__(self) -> "EpisodeRecorder":
        self.cell.on_step.append(self._on_step)
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        self.cell.on_step.remove(self._on_step)
        self.close()
        self._writer.close(ok=exc_type is None)


def bench_video(args: Any) -> dict[str, Any]:
    """Render (both views) + compose + encode frames of the default cell at 640 x 480, pinned to one core.

    The process (and so the ffmpeg encoder it spawns) is pinned to a single CPU and
    llvmpipe to one thread, so the number is what one core gives. Physics steps between
    frames are not timed.
    """
    import os
    import tempfile

    import mujoco

    from cell.config import CellConfig
    from cell.scene.pile import pile_boxes
    from cell.scene.compose import compile_model, compose

    frames = int(getattr(args, "frames", 0) or 90)
    settings = VideoSettings(width=640, height=480)
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})
    os.environ.setdefault("LP_NUM_THREADS", "1")  # read when the GL context is created
    try:
        config = CellConfig()
        rng = np.random.default_rng(0)
        arena, names = compose(config, pile_boxes(rng, config, config.pile.load_catalog()))
        model = compile_model(arena, names)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        box_geoms = [model.geom(n).id for n in names.boxes]
        renderer = CellViewRenderer(model, settings, frame_bin_camera(model, config, settings), box_geoms=box_geoms)
        composer = FrameComposer(settings)
        L, W, H = config.bins.grid_size()
        heightmap = rng.integers(0, H // 2, size=(L, W))
        ems = np.array([[0, 0, 0, L, W, H]])
        composer.set_insets(1.0 + rng.random((480, 640)),
                            heightmap_inset(heightmap, H, ems, (0, 0, 10, 8), composer.heightmap_width((L, W))))
        composer.lines = ("item 7", "utilization 31.2%", "failures: none")
        with tempfile.TemporaryDirectory() as tmp:
            wall = cpu = 0.0
            children = os.times().children_user + os.times().children_system
            with VideoWriter(Path(tmp) / "bench.mp4", settings) as writer:
                for _ in range(frames):
                    for _ in range(17):  # ~1/30 s of physics between frames
                        mujoco.mj_step(model, data)
                    t, c = time.perf_counter(), time.process_time()
                    writer.write(composer.compose(renderer.render(data)))
                    wall += time.perf_counter() - t
                    cpu += time.process_time() - c
                t = time.perf_counter()
            wall += time.perf_counter() - t  # flushing the encoder
            encoder_cpu = os.times().children_user + os.times().children_system - children
        renderer.close()
    finally:
        os.sched_setaffinity(0, affinity)
    return {
        "frames": frames, "width": settings.width, "height": settings.height,
        "frames_per_s": round(frames / wall, 2),
        "frames_per_cpu_s": round(frames / (cpu + encoder_cpu), 2),  # robust to other load on the core
        "target_frames_per_s": 15.0,
    }
