"""Where one packed box's time goes in `gopt-cell bench episode` (docs/profile.md).

Runs the bench with the same flags, each stage below wrapped in a timer that keeps its own
(exclusive) CPU and wall time: a stage's time leaves out the stages it calls, so the rows add
up to the episode. `--cprofile FILE` runs it under cProfile instead (the top functions by own
time are printed), to find what a stage's time is made of.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.profile_episode --episodes 1 --seed 0 --noise nominal
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import importlib
import inspect
import pstats
import sys
import time
from collections import defaultdict

# (module, attribute path, stage): each method on the class that defines it (`Cell` and `Episode`
# compose theirs from mixins); a function is replaced in every module that imported it
STAGES = [
    ("mujoco", "mj_step", "physics: mj_step"),
    ("cell.robot.execution", "Execution._execute", "controller loop (per step, Python)"),
    ("cell.robot.force_torque", "WristSensor.step", "wrist sensor (per step)"),
    ("cell.robot.motion", "ArmIK.solve", "IK"),
    ("cell.robot.motion", "ArmIK.line", "IK"),
    ("cell.robot.motion", "ArmIK.region_seed", "IK"),
    ("cell.robot.motion", "time_scale", "trajectory timing"),
    ("cell.cameras", "CameraRenderer.render", "render: depth"),
    ("cell.cameras", "CameraRenderer.silhouette", "render: self-filter silhouette"),
    ("cell.cameras", "CameraRenderer._renderer", "render: renderer creation"),
    ("cell.cameras", "CameraRenderer.own_depth", "render: own depth (station check)"),
    ("perception.noise", "SensorNoise.frame", "sensor noise"),
    ("perception.temporal", "expose", "exposure averaging"),
    ("cell.episode.sensing", "EpisodeSensing.look", "look (self-filter mask)"),
    ("perception.picking", "choose_pick", "perception: pick detection"),
    ("perception.picking", "pile_top", "perception: pile top"),
    ("perception.picking", "bin_points", "perception: depth -> bin points"),
    ("perception.tool_path", "SeenSurface.__init__", "perception: tool path"),
    ("perception.tool_path", "tube_meets", "perception: tool path"),
    ("perception.carry", "came_along", "perception: look after the lift"),
    ("perception.measure", "measure_box", "perception: box measurement"),
    ("perception.station_check", "lip_centre", "perception: station check"),
    ("perception.bin_map", "build_map", "perception: packing heightmap"),
    ("perception.heightmap", "build_heightmap", "perception: packing heightmap"),
    ("policy.observation", "build_observation", "planning: EMS + observation"),
    ("policy.gopt_agent", "GOPTPolicy.select", "planning: GOPT network"),
    ("cell.episode.placing", "EpisodePlacing.planning", "planning: support and fit"),
    ("cell.ground_truth", "true_heightmap", "judge and record"),
    ("cell.failures", "judge_placed", "judge and record"),
    ("cell.ground_truth", "fits_on_truth", "judge and record"),
    ("cell.episode.recording", "EpisodeRecording.record", "judge and record"),
    ("cell.sim", "Cell.__init__", "set-up: scene and pile"),
    ("cell.robot.execution", "Execution.settle", "settle (Python)"),
    ("cell.robot.picking", "Picking.pick", "robot tasks (Python)"),
    ("cell.robot.placing", "Placing.place", "robot tasks (Python)"),
    ("cell.robot.station", "Station.present_at_station", "robot tasks (Python)"),
    ("cell.robot.picking", "Picking.put_back", "robot tasks (Python)"),
    ("cell.robot.station", "Station.park", "robot tasks (Python)"),
    ("cell.episode.core", "Episode.__init__", "set-up: policy, cameras, first decision"),
]
SETUP = "Episode.__init__"  # what runs inside it is the episode's set-up


class Timers:
    """Exclusive time per stage: a stage's elapsed time less that of the stages it called."""

    def __init__(self) -> None:
        self.cpu: dict[tuple[str, str], float] = defaultdict(float)
        self.wall: dict[tuple[str, str], float] = defaultdict(float)
        self.calls: dict[tuple[str, str], int] = defaultdict(int)
        self.stack: list[list[float]] = []  # per open stage: children's cpu and wall
        self.setup = 0

    def wrap(self, fn, stage: str, qualname: str):
        if inspect.isgeneratorfunction(fn):  # a step that asks the policy: each stretch between its questions
            resume = self.wrap(lambda steps, answer: steps.send(answer), stage, qualname)

            @functools.wraps(fn)
            def timed_steps(*args, **kwargs):
                steps, answer = fn(*args, **kwargs), None
                while True:
                    try:
                        question = resume(steps, answer)
                    except StopIteration as done:
                        return done.value
                    answer = yield question
            return timed_steps

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            self.setup += qualname == SETUP
            self.stack.append([0.0, 0.0])
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                c, w = time.process_time() - c0, time.perf_counter() - w0
                inner = self.stack.pop()
                key = ("setup" if self.setup else "loop", stage)
                self.cpu[key] += c - inner[0]
                self.wall[key] += w - inner[1]
                self.calls[key] += 1
                if self.stack:
                    self.stack[-1][0] += c
                    self.stack[-1][1] += w
                self.setup -= qualname == SETUP
        return timed


def instrument(timers: Timers) -> None:
    for module_name, path, stage in STAGES:
        module = importlib.import_module(module_name)
        owner_path, _, name = path.rpartition(".")
        owner = functools.reduce(getattr, owner_path.split("."), module) if owner_path else module
        original = getattr(owner, name)
        timed = timers.wrap(original, stage, path)
        setattr(owner, name, timed)
        if owner_path:
            continue
        for other in list(sys.modules.values()):  # `from module import name` copies
            if getattr(other, "__name__", "").split(".")[0] in ("cell", "perception", "policy") and \
                    getattr(other, name, None) is original:
                setattr(other, name, timed)


def table(timers: Timers, total_cpu: float, total_wall: float, items: int, phase: str) -> str:
    keys = sorted((k for k in timers.cpu if k[0] == phase), key=lambda k: -timers.cpu[k])
    cpu_sum, wall_sum = sum(timers.cpu[k] for k in keys), sum(timers.wall[k] for k in keys)
    rows = [(k[1], timers.calls[k], timers.cpu[k], timers.wall[k]) for k in keys]
    rows.append(("everything else", 0, total_cpu - cpu_sum, total_wall - wall_sum))
    out = [f"{phase}: {total_cpu:.2f} s CPU, {total_wall:.2f} s wall, {items} boxes packed",
           "| stage | calls | CPU s | CPU % | CPU s per box | wall s |", "|---|---:|---:|---:|---:|---:|"]
    for stage, calls, c, w in rows:
        out.append(f"| {stage} | {calls or ''} | {c:.2f} | {100 * c / total_cpu:.1f} | {c / max(items, 1):.3f} | {w:.2f} |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cprofile", metavar="FILE", help="run under cProfile, stats to FILE, no stage timers")
    own, rest = parser.parse_known_args()
    from cell import cli

    cli.choose_gl_backend()  # as `gopt-cell` does, before mujoco and numpy are imported
    cli.one_blas_thread()
    args = cli.build_parser().parse_args(["bench", "episode", *rest])
    from cell.commands.bench import _bench_function

    bench = _bench_function("episode")
    timers = Timers()
    if own.cprofile:
        profiler = cProfile.Profile()
        result = profiler.runcall(bench, args)
        profiler.dump_stats(own.cprofile)
        pstats.Stats(own.cprofile).sort_stats("tottime").print_stats(30)
    else:
        instrument(timers)
        result = bench(args)
    print({k: result[k] for k in ("items_packed", "wall_s", "setup_s", "cpu_s", "sim_s", "real_time_factor")})
    if own.cprofile:
        return
    setup_keys = [k for k in timers.cpu if k[0] == "setup"]
    setup_cpu, setup_wall = sum(timers.cpu[k] for k in setup_keys), sum(timers.wall[k] for k in setup_keys)
    print(table(timers, result["cpu_s"] - setup_cpu, result["wall_s"] - setup_wall, result["items_packed"], "loop"))
    print(table(timers, setup_cpu, setup_wall, result["items_packed"], "setup"))


if __name__ == "__main__":
    main()
