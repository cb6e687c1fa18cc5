"""A plug-in policy driving the physical episode through its Gymnasium env.

    MUJOCO_GL=egl .venv/bin/python examples/gym_plugin_policy.py [--seed 0] [--steps 3]
        [--noise nominal] [--buffer 0.7] [--cell PRESET] [--config F.toml] [--frame FILE.png]

`gymnasium.make("gopt_cell/PickAndPack-v0", ...)` (registered on `import cell`) takes the
keyword arguments of `gopt-cell run`: `cell`, `config`, `catalog`, `noise`, `buffer`, `seed`.
`reset` builds the cell and picks and measures the first box; each `step(action)` places it
(the action is the policy's, on the measured heightmap), lets it settle, judges it and picks
and measures the next. The reward is the true volume fraction of the packing bin the step
added; `info["item"]` is the placed item's record, `info["record"]` the episode's at the end.
The policy here is `examples/corner_policy.py`'s `CornerPolicy`, which knows only the
`Observation` (`env.unwrapped.observation`; the dict observation holds the same arrays).
"""

import argparse
import sys
from pathlib import Path

import gymnasium

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout's `cell` and `examples`, run from anywhere
import cell  # noqa: E402,F401  registers gopt_cell/PickAndPack-v0
from examples.corner_policy import CornerPolicy  # noqa: E402
from policy.errors import InputError  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="seed of the pile and the sensor noise (default 0)")
    parser.add_argument("--steps", type=int, default=3, help="steps to take at most (default 3)")
    parser.add_argument("--noise", default="nominal", help="sensing noise profile: none, nominal or high")
    parser.add_argument("--buffer", default="0.7", help="buffer around each box, cm, or adaptive (default 0.7)")
    parser.add_argument("--cell", metavar="PRESET", help="cell preset to start from (default: the default cell)")
    parser.add_argument("--config", metavar="FILE.toml", help="cell configuration over the preset")
    parser.add_argument("--frame", metavar="FILE.png", help="save the last step's video frame (render())")
    args = parser.parse_args()
    buffer = args.buffer if args.buffer == "adaptive" else float(args.buffer)

    policy = CornerPolicy()
    try:
        env = gymnasium.make("gopt_cell/PickAndPack-v0", cell=args.cell, config=args.config, noise=args.noise,
                             buffer=buffer, seed=args.seed, render_mode="rgb_array" if args.frame else None)
        obs, info = env.reset()
    except InputError as exc:  # bad input: one line, as the CLI says it
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    total, done = 0.0, "end_reason" in info
    for step in range(args.steps):
        if done:
            break
        action = policy.select(env.unwrapped.observation)
        obs, reward, done, _, info = env.step(action)
        total += reward
        placed = ", ".join(f"box {it['box']} at cell ({it['plan']['x']}, {it['plan']['y']}, {it['plan']['z']})"
                           for it in info["items"]) or "nothing placed (the box is still in the hand)"
        print(f"step {step}: action {action}: {placed}; reward {reward:.4f}")
    if args.frame:
        import cv2

        cv2.imwrite(args.frame, env.render()[..., ::-1])  # RGB to OpenCV's BGR
    print(f"true utilization {100 * total:.1f}% after {step + 1} steps"
          + (f"; the episode ended: {info['end_reason']}" if done else ""))
    env.close()


if __name__ == "__main__":
    main()
