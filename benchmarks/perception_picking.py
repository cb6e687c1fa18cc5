"""Pick detection on the real cell's source pile as it empties, against the simulator.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.perception_picking --seeds 10 --noise nominal

For each seed, the default cell's pile (cell.sim.Cell): perception chooses a pick on the
source camera's (noisy) frame; the pick counts as good when its point lies on the top
face of a box (the box under the point: within 5 mm of its top face's plane and inside
the face); it is also counted on the wider test the cell's pick needs (inside the face,
within the guarded approach's `motion.slow_distance`, 30 mm, of its plane along the
normal: `Cell.pick` descends that far past the point until the cup touches). Then that
box (or, when nothing was found, the ideal sensing's first candidate) is taken out of
the bin, the pile settles and the next state is judged, until the bin is empty or
`--states` states per seed.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
from tqdm import tqdm

from benchmarks import perception_cell as pc
from cell.cameras import CameraRenderer
from cell.scene.truth import TrueBox
from cell.sim import Cell
from perception.noise import SensorNoise, noise_profile
from perception.picking import choose_pick

ON_FACE_M = 0.005


def box_under(cell: Cell, point: np.ndarray, tol: float = ON_FACE_M) -> TrueBox | None:
    """The box whose top face holds `point` (world) within `tol` of its plane, if any."""
    for b in cell.true_boxes():
        if b.location != "source":
            continue
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, b.quat)
        local = R.reshape(3, 3).T @ (point - b.pos)
        a1, a2 = [k for k in range(3) if k != b.up_axis]
        if (abs(abs(local[b.up_axis]) - b.height / 2) < tol and abs(local[a1]) <= b.size[a1] / 2
                and abs(local[a2]) <= b.size[a2] / 2 and np.sign(local[b.up_axis]) == np.sign(R.reshape(3, 3)[2, b.up_axis])):
            return b
    return None


def judge_seed(seed: int, noise: str, states: int) -> list[dict]:
    cell = pc.make_cell(seed)
    renderer = CameraRenderer(cell.model)
    grid = pc.source_grid(cell)
    sensor = SensorNoise(noise_profile(noise), seed)
    out = []
    try:
        for _ in range(states):
            left = [b for b in cell.true_boxes() if b.location == "source"]
            if not left:
                break
            frame = sensor.frame(pc.render(cell, renderer, "source"))
            res = choose_pick(frame, grid)
            box = box_under(cell, res.target.position) if res.ok else None
            reached = res.ok and box_under(cell, res.target.position, cell.config.motion.slow_distance) is not None
            out.append({"seed": seed, "left": len(left), "found": res.ok, "on_face": box is not None,
                        "within_approach": reached, "reason": res.reason[:120]})
            if box is None:
                ideal = cell.true_pick_candidates()
                box = ideal[0] if ideal else max(left, key=lambda b: b.top_center[2])
            pc.take_out(cell, box.index)
    finally:
        renderer.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--noise", default="nominal")
    ap.add_argument("--states", type=int, default=40)
    args = ap.parse_args()
    rows = []
    for seed in tqdm(range(args.seeds), desc="seeds"):
        rows += judge_seed(seed, args.noise, args.states)
    good = [r["found"] and r["on_face"] for r in rows]
    print(f"{len(rows)} states over {args.seeds} seeds ({args.noise}): pick found {np.mean([r['found'] for r in rows]):.1%}, "
          f"found and on a true top face {np.mean(good):.1%} (within the guarded approach: "
          f"{np.mean([r['within_approach'] for r in rows]):.1%})")
    fails = {}
    for r in rows:
        if not r["found"]:
            fails[r["reason"][:60]] = fails.get(r["reason"][:60], 0) + 1
    for k, v in sorted(fails.items(), key=lambda kv: -kv[1])[:8]:
        print(f"  {v:3d}  {k}")


if __name__ == "__main__":
    main()
