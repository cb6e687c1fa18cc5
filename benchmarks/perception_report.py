"""Perception error distributions per noise profile, against MuJoCo's true poses.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.perception_report --n 100 --out runs/perception_report.json

For each of `n` seeds: a packing bin with 12-14 random boxes seen by one overhead
camera (heightmap), a random box held over the station camera (measurement) and a
source bin pile (pick). The scene is rendered once; each profile then adds its own
noise (seeded by the scene seed, a fresh calibration error per camera and seed), and
each look averages exposures as the cell's cameras do (`cameras.exposure_target_noise_m`).
Prints a Markdown table (the README's) and writes every number as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from benchmarks import perception_scenes as ps
from cell.cameras import CameraRenderer
from cell.config import CamerasConfig
from perception.camera import Pose
from perception.heightmap import BinGrid, HeightmapConfig, build_heightmap, heights_to_cells
from perception.measure import measure_box, wrap_half_turn
from perception.noise import PROFILES, SensorNoise
from perception.picking import choose_pick
from perception.temporal import expose
from policy.files import atomic_write_text

TAU = 0.002  # overlaps thinner than this are ambiguous in the truth (see tests)
CAMERAS = CamerasConfig()  # the cell's exposure rule


def _look(clean, noise, seed: int):
    """The frame as the cell's cameras give it: exposures averaged (perception.temporal)."""
    sensor = SensorNoise(noise, seed)
    return expose(lambda: sensor.frame(clean), CAMERAS.exposure_target_noise_m, CAMERAS.max_exposures)


def _sim(xml: str):
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _stats(values) -> dict:
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std()), "max_abs": float(np.abs(a).max()), "n": int(a.size)}


def heightmap_errors(seed: int, cfg: HeightmapConfig) -> dict[str, dict]:
    rng = np.random.default_rng(seed)
    grid = ps.default_grid(float(rng.uniform(-0.3, 0.3)))
    boxes = ps.random_bin_boxes(rng, grid, int(rng.integers(12, 15)))
    model, data = _sim(ps.bin_scene(grid, boxes).xml)
    renderer = CameraRenderer(model)
    clean = renderer.render(data, "overhead", ps.WIDTH, ps.HEIGHT)
    renderer.close()
    truth = ps.boxes_from_sim(model, data, grid.pose)
    H = grid.shape[2]
    strict = heights_to_cells(ps.true_heights(truth, grid), grid.cell, H, cfg.ceil_tolerance)
    shrunk = heights_to_cells(ps.true_heights(truth, grid, -TAU), grid.cell, H, cfg.ceil_tolerance)
    exact = ps.true_heights(truth, grid)
    inner = (ps.true_heights(truth, grid, -grid.cell) == ps.true_heights(truth, grid, grid.cell)) & (exact > 0)
    out = {}
    for name, noise in PROFILES.items():
        res = build_heightmap(_look(clean, noise, seed), grid, cfg)
        if not res.ok:
            out[name] = {"ok": False}
            continue
        vis = ~res.occluded
        # cell error: distance to the truth band [shrunk, strict], in mm
        err = np.where(res.heightmap > strict, res.heightmap - strict, np.minimum(res.heightmap - shrunk, 0))
        err_mm = err * grid.cell * 1e3
        out[name] = {
            "ok": True,
            "cell_err_mm_visible": err_mm[vis],
            "cell_err_mm_all": err_mm.ravel(),
            "equal_visible": float((err[vis] == 0).mean()),
            "below_truth_cells": float((res.heightmap < shrunk).mean()),
            "occluded": float(res.occluded.mean()),
            "top_height_err_mm": (res.heights_m - exact)[inner & vis] * 1e3,
            "mean_abs_mm": float(np.abs(err_mm).mean()),
        }
    return out


def measure_errors(seed: int) -> dict[str, dict]:
    rng = np.random.default_rng(10_000 + seed)
    l, w = np.sort(rng.uniform(0.05, 0.16, 2))[::-1]
    l = max(l, w + 0.01)
    half = np.array([l, w, rng.uniform(0.05, 0.16)]) / 2
    yaw, offset, tcp_yaw = rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(-0.015, 0.015, 2), rng.uniform(-np.pi, np.pi)
    scene = ps.station_scene(half, yaw, offset, tcp_yaw=tcp_yaw)
    model, data = _sim(scene.xml)
    renderer = CameraRenderer(model)
    clean = renderer.render(data, scene.camera, ps.WIDTH, ps.HEIGHT)
    renderer.close()
    out = {}
    for name, noise in PROFILES.items():
        m = measure_box(_look(clean, noise, seed), scene.tcp)
        out[name] = {"ok": m.ok} if not m.ok else {
            "ok": True,
            "length_mm": (m.length - 2 * half[0]) * 1e3,
            "width_mm": (m.width - 2 * half[1]) * 1e3,
            "height_mm": (m.height - 2 * half[2]) * 1e3,
            "offset_mm": float(np.linalg.norm(m.offset - offset)) * 1e3,
            "yaw_deg": float(np.degrees(wrap_half_turn(m.yaw - yaw))),
        }
    return out


def pick_errors(seed: int) -> dict[str, dict]:
    rng = np.random.default_rng(20_000 + seed)
    grid = BinGrid(Pose(ps.yaw_matrix(float(rng.uniform(-0.5, 0.5))), np.array([0.0, 0.5, 0.05])), (0.45, 0.35, 0.25))
    boxes = ps.random_bin_boxes(rng, grid, 10)
    model, data = _sim(ps.bin_scene(grid, boxes).xml)
    renderer = CameraRenderer(model)
    clean = renderer.render(data, "overhead", ps.WIDTH, ps.HEIGHT)
    renderer.close()
    truth = ps.boxes_from_sim(model, data, grid.pose)
    out = {}
    for name, noise in PROFILES.items():
        res = choose_pick(_look(clean, noise, seed), grid)
        if not res.ok:
            out[name] = {"ok": False, "on_face": False}
            continue
        p = grid.pose.inverse().apply(res.target.position)
        # the box whose top face is under the point (xy inside), highest first
        under = [b for b in truth if np.all(np.abs((ps.yaw_matrix(b.yaw).T @ (p - b.center))[:2]) <= b.half[:2])]
        b = max(under, key=lambda b: b.top) if under else None
        out[name] = {"ok": True, "on_face": b is not None and abs(p[2] - b.top) < 0.005,
                     "height_mm": (p[2] - b.top) * 1e3 if b is not None else np.nan,
                     "highest_gap_mm": (max(t.top for t in truth) - b.top) * 1e3 if b is not None else np.nan}
    return out


def summarize(rows: list[dict], keys: list[str]) -> dict:
    summary = {}
    for profile in PROFILES:
        good = [r[profile] for r in rows if r[profile].get("ok")]
        s = {"n": len(rows), "ok": len(good)}
        for k in keys:
            vals = np.concatenate([np.atleast_1d(np.asarray(g[k], dtype=np.float64)) for g in good]) if good else np.zeros(0)
            vals = vals[np.isfinite(vals)]
            s[k] = _stats(vals) if vals.size else None
        for k in ("equal_visible", "below_truth_cells", "occluded", "on_face"):
            if good and k in good[0]:
                s[k] = float(np.mean([g[k] for g in good]))
        summary[profile] = s
    return summary


def _fmt(s: dict | None) -> str:
    return "-" if s is None else f"{s['mean']:+.2f} / {s['std']:.2f} / {s['max_abs']:.2f}"


def markdown(report: dict) -> str:
    lines = ["| profile | quantity | mean / std / max abs |", "|---|---|---|"]
    for profile in PROFILES:
        hm, me, pk = (report[k][profile] for k in ("heightmap", "measure", "pick"))
        lines += [
            f"| {profile} | heightmap cell error, visible cells (mm) | {_fmt(hm['cell_err_mm_visible'])} |",
            f"| {profile} | heightmap cell error, all cells (mm) | {_fmt(hm['cell_err_mm_all'])} |",
            f"| {profile} | heightmap: visible cells exact / cells below truth / occluded | "
            f"{hm['equal_visible']:.2%} / {hm['below_truth_cells']:.3%} / {hm['occluded']:.1%} |",
            f"| {profile} | top-face height error, float (mm) | {_fmt(hm['top_height_err_mm'])} |",
            f"| {profile} | box length error (mm) | {_fmt(me['length_mm'])} |",
            f"| {profile} | box width error (mm) | {_fmt(me['width_mm'])} |",
            f"| {profile} | box height error (mm) | {_fmt(me['height_mm'])} |",
            f"| {profile} | in-hand offset error, norm (mm) | {_fmt(me['offset_mm'])} |",
            f"| {profile} | in-hand yaw error (deg) | {_fmt(me['yaw_deg'])} |",
            f"| {profile} | pick point height vs true top (mm), on a top face | "
            f"{_fmt(pk['height_mm'])}, {pk.get('on_face', 0):.0%} of {pk['n']} |",
        ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=100, help="seeded scenes per quantity")
    parser.add_argument("--out", type=Path, default=Path("runs/perception_report.json"))
    args = parser.parse_args(argv)
    cfg = HeightmapConfig()
    hm = [heightmap_errors(s, cfg) for s in tqdm(range(args.n), desc="heightmaps")]
    me = [measure_errors(s) for s in tqdm(range(args.n), desc="measurements")]
    pk = [pick_errors(s) for s in tqdm(range(args.n), desc="picks")]
    report = {
        "n": args.n,
        "heightmap": summarize(hm, ["cell_err_mm_visible", "cell_err_mm_all", "top_height_err_mm"]),
        "measure": summarize(me, ["length_mm", "width_mm", "height_mm", "offset_mm", "yaw_deg"]),
        "pick": summarize(pk, ["height_mm", "highest_gap_mm"]),
    }
    atomic_write_text(args.out, json.dumps(report, indent=1))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
