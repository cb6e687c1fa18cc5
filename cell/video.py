"""Rollout videos: H.264 (yuv420p, +faststart) mp4 that browsers play, via imageio-ffmpeg.

Each frame is the overview camera with two insets on the right, the packing bin's
depth image and the measured heightmap with the EMS candidates (outlines) and the
chosen placement (filled), and a text overlay (item count, utilization, failures).
The insets change once per item, so they are drawn once per item and only pasted per
frame: a frame costs one RGB render, one paste and one encode.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from policy.errors import InputError
from policy.files import atomic_output

INSET_FRACTION = 0.3  # inset width as a fraction of the frame width
FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class VideoSettings:
    fps: float = 30.0
    width: int = 640
    height: int = 480
    speed: float = 4.0  # simulated seconds per second of video (an episode is minutes long)

    def __post_init__(self) -> None:
        if not (1 <= self.fps <= 120):
            raise InputError(f"video fps must be between 1 and 120, got {self.fps:g}")
        if not (0.1 <= self.speed <= 100):
            raise InputError(f"video speed must be between 0.1 and 100 x real time, got {self.speed:g}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (64 <= v <= 3840) or v % 2:
                raise InputError(f"video {name} must be an even number of pixels in [64, 3840], got {v}")


class VideoWriter:
    """Frames in, an mp4 out; the file appears under its name only once it is complete."""

    def __init__(self, path: str | Path, settings: VideoSettings) -> None:
        import imageio_ffmpeg

        self.settings = settings
        self.frames = 0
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


class FrameComposer:
    """Pastes the current insets and status text onto overview frames."""

    def __init__(self, settings: VideoSettings) -> None:
        self.settings = settings
        self.inset_width = int(settings.width * INSET_FRACTION) // 2 * 2
        self._insets: list[np.ndarray] = []
        self.lines: Sequence[str] = ()

    def set_insets(self, depth: np.ndarray, heightmap_img: np.ndarray) -> None:
        w = self.inset_width
        h = int(round(depth.shape[0] * w / depth.shape[1]))
        self._insets = [depth_inset(depth, (w, h)), heightmap_img]

    def compose(self, overview: np.ndarray) -> np.ndarray:
        frame = overview.copy()
        x0, y = self.settings.width - self.inset_width - 4, 4
        for inset in self._insets:
            h = min(inset.shape[0], self.settings.height - y)
            if h <= 0:
                break
            frame[y:y + h, x0:x0 + inset.shape[1]] = inset[:h]
            y += h + 4
        if self.lines:
            scale = self.settings.height / 480
            step = int(20 * scale)
            width = max(cv2.getTextSize(line, FONT, 0.5 * scale, 1)[0][0] for line in self.lines)
            panel = frame[: step * len(self.lines) + step // 2, : min(width + 12, x0 - 4)]
            panel[:] = panel // 3  # darkened backdrop: the text reads on any scene
            for i, line in enumerate(self.lines):
                cv2.putText(frame, line, (6, step * (i + 1)), FONT, 0.5 * scale, (255, 255, 255), 1, cv2.LINE_AA)
        return frame


class OverviewRenderer:
    """RGB frames of a MuJoCo camera for video only, so without the costly extras.

    On llvmpipe (software GL) 4x multisampling, shadows and reflections cost about 3x
    the plain render at 640 x 480; they are switched off for this renderer only.
    """

    def __init__(self, model: Any, camera: str, settings: VideoSettings) -> None:
        import mujoco

        samples = model.vis.quality.offsamples
        model.vis.quality.offsamples = 0  # read once, when the GL context is made
        try:
            self._renderer = mujoco.Renderer(model, settings.height, settings.width)
        finally:
            model.vis.quality.offsamples = samples
        self._camera = camera
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def render(self, data: Any) -> np.ndarray:
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()


@dataclass(frozen=True)
class VideoOutput:
    """Where an episode's video goes and how it looks."""

    path: Path
    settings: VideoSettings = VideoSettings()


class EpisodeRecorder:
    """Films an episode while physics runs: one overview frame every `speed / fps` simulated s.

    The cell steps physics inside its own motion code, so frames are taken from its
    per-step hook (`Cell.on_step`), attached only while recording.
    """

    def __init__(self, cell: Any, output: VideoOutput, camera: str = "overview") -> None:
        self.cell, self.data, self.settings = cell, cell.data, output.settings
        self.composer = FrameComposer(output.settings)
        self._renderer = OverviewRenderer(cell.model, camera, output.settings)
        self._writer = VideoWriter(output.path, output.settings)
        self._period = output.settings.speed / output.settings.fps
        self._next = float(cell.data.time)

    @property
    def frames(self) -> int:
        return self._writer.frames

    def set_plan(self, depth: np.ndarray, heightmap: np.ndarray, bin_height: int, ems_raw: np.ndarray,
                 chosen: tuple[int, int, int, int] | None) -> None:
        inset = heightmap_inset(heightmap, bin_height, ems_raw, chosen, self.composer.inset_width)
        self.composer.set_insets(depth, inset)

    def capture(self) -> None:
        """One frame now (also used for stills between motions)."""
        self._writer.write(self.composer.compose(self._renderer.render(self.data)))

    def _on_step(self) -> None:
        if self.data.time + 1e-9 >= self._next:
            self._next += self._period
            self.capture()

    def __enter__(self) -> "EpisodeRecorder":
        self.cell.on_step.append(self._on_step)
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        self.cell.on_step.remove(self._on_step)
        self._renderer.close()
        self._writer.close(ok=exc_type is None)


def bench_video(args: Any) -> dict[str, Any]:
    """Render + compose + encode frames of the default cell at 640 x 480, pinned to one core.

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
        renderer = OverviewRenderer(model, "overview", settings)
        composer = FrameComposer(settings)
        L, W, H = config.bins.grid_size()
        heightmap = rng.integers(0, H // 2, size=(L, W))
        ems = np.array([[0, 0, 0, L, W, H]])
        composer.set_insets(1.0 + rng.random((480, 640)),
                            heightmap_inset(heightmap, H, ems, (0, 0, 10, 8), composer.inset_width))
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
