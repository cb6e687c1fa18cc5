"""Fused packing-bin heightmap versus the centred camera alone, on seeded scenes with tall boxes.

Scenes are the packing bin (56 x 36.5 x 21 cm) with tall boxes (10-18 cm) standing on
its floor and more boxes resting on them or beside them, rendered from the cell's three
packing-bin cameras (`FUSED_VIEWS`, as `CamerasConfig` places them over its packing
bin). The share of over-read cells (heightmap above the truth) and of cells below the
truth (beyond the rounding margin and `TAU_M` at box edges) is reported for the first
view (the centred camera) and for all views fused, on the same scenes, under each noise
profile; and the time of one view's and of the fused heightmap (wall and thread CPU).

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.heightmap_fusion --scenes 20 [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from benchmarks import perception_scenes as ps
from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.scene.compose import camera_xyaxes
from perception.camera import DepthFrame
from perception.heightmap import BinGrid, HeightmapConfig, build_heightmap, heights_to_cells
from perception.noise import SensorNoise, noise_profile

TAU_M = {"none": 0.002, "nominal": 0.004, "high": 0.008}  # box edges this close to a cell may read either way
FUSED_VIEWS = ("packing", "packing_left", "packing_right")  # the cell's packing-bin cameras, centred one first


@dataclass(frozen=True)
class FusionScene:
    seed: int
    grid: BinGrid
    boxes: list[ps.SceneBox]  # bin frame
    frames: list[DepthFrame]  # one per camera of the scene's views, in their order


def tall_boxes(rng: np.random.Generator, grid: BinGrid, n_tall: int = 6, n_more: int = 8,
               gap: float = 0.01) -> list[ps.SceneBox]:
    """`n_tall` boxes 10-18 cm tall on the floor, at least `gap` apart, then up to `n_more`
    boxes (up to 12 cm) resting on whatever is below them."""
    L, W, _ = grid.inner_size
    boxes: list[ps.SceneBox] = []
    for _ in range(200 * n_tall):
        if len(boxes) == n_tall:
            break
        half = np.array([*rng.uniform(0.03, 0.08, 2), rng.uniform(0.05, 0.09)])
        yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        ext = np.array([c * half[0] + s * half[1], s * half[0] + c * half[1]]) + 0.002
        if np.any(2 * ext >= [L, W]):
            continue
        xy = rng.uniform(ext, np.array([L, W]) - ext)
        grown = half + [gap / 2, gap / 2, 0.0]
        if any(ps._rects_overlap(ps.SceneBox(b.center, b.yaw, b.half + [gap / 2, gap / 2, 0.0]), xy, yaw, grown)
               for b in boxes):
            continue
        boxes.append(ps.SceneBox(np.array([xy[0], xy[1], half[2]]), yaw, half))
    return ps.random_bin_boxes(rng, grid, n_more, existing=tuple(boxes))


def packing_cameras_xml(grid: BinGrid, config: CellConfig, views: tuple[str, ...]) -> str:
    """The cell's cameras `views`, placed relative to `grid` (yaw 0) as they are relative to
    the cell's packing bin (inner floor centre)."""
    b = config.bins
    floor_centre = np.array([*b.packing.center_xy, b.table_height + b.packing.floor_thickness])
    here = grid.pose.apply(np.array([grid.inner_size[0] / 2, grid.inner_size[1] / 2, 0.0]))
    xml = []
    for name in views:
        cam = config.cameras.named()[name]
        moved = type(cam)(tuple(np.array(cam.pos) - floor_centre + here), tuple(np.array(cam.target) - floor_centre + here),
                          cam.up, cam.fovy_deg, cam.width, cam.height)
        axes = " ".join(f"{v:.9g}" for v in camera_xyaxes(moved))
        pos = " ".join(f"{v:.9g}" for v in moved.pos)
        xml.append(f'<camera name="{name}" pos="{pos}" xyaxes="{axes}" fovy="{cam.fovy_deg}"/>')
    return "\n".join(xml)


def render_scene(seed: int, views: tuple[str, ...] = FUSED_VIEWS, config: CellConfig | None = None) -> FusionScene:
    config = config or CellConfig()
    grid = ps.default_grid(0.0)
    boxes = tall_boxes(np.random.default_rng(seed), grid)
    xml = ps.bin_scene(grid, boxes).xml.replace("</worldbody>", packing_cameras_xml(grid, config, views) + "\n  </worldbody>")
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    try:
        frames = [renderer.render(data, name, config.cameras.named()[name].width, config.cameras.named()[name].height)
                  for name in views]
    finally:
        renderer.close()
    return FusionScene(seed, grid, ps.boxes_from_sim(model, data, grid.pose), frames)


def truth_cells(scene: FusionScene, eps: float, margin_m: float) -> np.ndarray:
    """True heights in cells, footprints grown by `eps` (shrunk if negative), rounded as
    the heightmap rounds (`margin_m` below a cell boundary stays in the cell below)."""
    g = scene.grid
    return heights_to_cells(ps.true_heights(scene.boxes, g, eps), g.cell, g.shape[2], margin_m / g.cell)


def over_read(heightmap: np.ndarray, strict: np.ndarray) -> np.ndarray:
    return heightmap > strict


def noisy(frames: list[DepthFrame], profile: str, seed) -> list[DepthFrame]:
    """The frames as the cell gets them: one calibration error per camera, fresh image noise."""
    noise = SensorNoise(noise_profile(profile), np.random.default_rng(seed))
    return [noise.frame(f) for f in frames]


def _shares(res, scene: FusionScene, profile: str) -> dict[str, float]:
    strict = truth_cells(scene, 0.0, res.round_margin_m)
    shrunk = truth_cells(scene, -TAU_M[profile], res.round_margin_m)
    return {"over_read": float(over_read(res.heightmap, strict).mean()),
            "over_cells_x_height": float(np.clip(res.heightmap - strict, 0, None).mean()),
            "below_truth": float((res.heightmap < shrunk).mean()),
            "occluded": float(res.occluded.mean())}


def compare(n_scenes: int, profiles: tuple[str, ...] = ("none", "nominal", "high")) -> dict:
    cfg = HeightmapConfig()
    out: dict = {"views": list(FUSED_VIEWS), "scenes": n_scenes}
    scenes = [render_scene(s) for s in range(n_scenes)]
    for profile in profiles:
        rows: dict[str, list[dict[str, float]]] = {"single": [], "fused": []}
        for sc in scenes:
            frames = sc.frames if profile == "none" else noisy(sc.frames, profile, sc.seed)
            rows["single"].append(_shares(build_heightmap(frames[0], sc.grid, cfg), sc, profile))
            rows["fused"].append(_shares(build_heightmap(frames, sc.grid, cfg), sc, profile))
        out[profile] = {k: {m: {"mean": float(np.mean([r[m] for r in v])), "max": float(np.max([r[m] for r in v]))}
                            for m in v[0]} for k, v in rows.items()}
    frames = noisy(scenes[0].frames, "nominal", 0)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        for key, fs in (("single", frames[:1]), ("fused", frames)):
            build_heightmap(fs, scenes[0].grid, cfg)
            wall, cpu = [], []
            for _ in range(15):
                t0, c0 = time.perf_counter(), time.thread_time()
                build_heightmap(fs, scenes[0].grid, cfg)
                cpu.append(time.thread_time() - c0)
                wall.append(time.perf_counter() - t0)
            out[f"{key}_ms"], out[f"{key}_cpu_ms"] = (round(1e3 * float(np.median(t)), 2) for t in (wall, cpu))
    finally:
        cv2.setNumThreads(threads)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = compare(args.scenes)
    if args.json:
        print(json.dumps(res, indent=1))
        return
    print(f"views {res['views']}, {res['scenes']} scenes; heightmap (nominal frames, median, one core) "
          f"{res['single_ms']} ms ({res['single_cpu_ms']} ms CPU) one view, {res['fused_ms']} ms ({res['fused_cpu_ms']} ms CPU) fused")
    for profile in ("none", "nominal", "high"):
        for k in ("single", "fused"):
            r = res[profile][k]
            print(f"{profile:8s} {k:7s} over-read {100 * r['over_read']['mean']:5.2f}% (max {100 * r['over_read']['max']:5.2f}%)"
                  f"  below truth {100 * r['below_truth']['mean']:.3f}% (max {100 * r['below_truth']['max']:.3f}%)"
                  f"  occluded {100 * r['occluded']['mean']:5.2f}%")


if __name__ == "__main__":
    main()
