"""What the cell decides with cannot reach the simulator's truth (docs/wrist-sensing.md keeps the list).

An AST walk over the cell's own code (every module of `cell/` but the simulator and the judges
themselves, `cell/sim.py` with the robot's moves under physics (`SIMULATOR`), `cell/ground_truth.py`,
`cell/failures.py`, and the scene, `cell/scene/`, its truth `cell/scene/truth.py`): every read of the truth API happens inside a function on `ALLOWED`, the
judging and recording places, and nowhere else; inside those, what a truth read returns
(and what is computed from it) never goes into a decision: a call of the cell's own motion,
planning, sensing or perception. `perception/` and `policy/` never import `cell` or MuJoCo,
and no decision code reads the noise generator's settings. `ALLOWED` and the list in
docs/wrist-sensing.md name the same places.
"""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

from perception.noise import NoiseConfig

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "wrist-sensing.md"

# the truth API: the simulator's true state (cell/scene/truth.py, cell/ideal.py: parts of cell.sim.Cell), the judges (cell/ground_truth.py,
# cell/failures.py) and what a move's outcome reports of the physics
TRUTH_METHODS = {"true_box", "true_boxes", "true_grasp", "true_payload", "true_pick_candidates", "box_contacts",
                 "max_penetration", "physics_warnings", "_location", "_covered", "_blocked"}
TRUTH_FUNCTIONS = {"true_heightmap", "true_utilization", "fits_on_truth", "box_corners", "fully_inside",
                   "judge_placement", "judge_placed", "judge_neighbours"}
TRUTH_ATTRIBUTES = {"final", "max_contact_force", "rest_time_s", "put_back_force", "max_pull", "max_moment", "let_go"}
# raw MuJoCo state: the true poses, speeds, contacts, forces and masses (`data.time`, the clock, is not)
DATA_FIELDS = {"xpos", "xquat", "xmat", "xipos", "geom_xpos", "geom_xmat", "qpos", "qvel", "qacc", "cvel",
               "cfrc_ext", "cfrc_int", "contact", "ncon", "efc_force", "sensordata", "qfrc_constraint"}
MODEL_FIELDS = {"body_mass", "body_inertia", "body_ipos", "geom_size"}

# (module, function) -> why it may read the truth: judging and recording only
ALLOWED = {
    ("cell/episode/core.py", "Episode.item_steps"):
        "reads the box in hand and the placed boxes for the record and the judges (true size, payload, poses)",
    ("cell/episode/judge.py", "EpisodeJudging.judge_item"): "judges the placement and its neighbours on the truth",
    ("cell/episode/recording.py", "EpisodeRecording.item_record"):
        "records the item (true size, payload, settled pose, heightmap error, peak contact force)",
    ("cell/episode/placing.py", "EpisodePlacing.place_chosen"):
        "counts the way back up from a slot found taken as a carrying move (dangerous operations)",
    ("cell/episode/picking.py", "EpisodePicking.pick"): "records the peak cup load lifting the box out (the seal's physics)",
    ("cell/episode/picking.py", "EpisodePicking.put_back"): "counts a put-back that met something hard (dangerous operations)",
    ("cell/episode/sensing.py", "EpisodeSensing.look_at_bin"): "the true heightmap beside the map: its under-read, for the record",
    ("cell/episode/core.py", "Episode.box_to_pack"): "judges a no_fit end on the true surface (false_no_fit)",
    ("cell/staging.py", "Shelf.set_down"): "counts a staging set-down that met something hard (dangerous operations)",
    ("cell/staging.py", "Shelf.put_back"): "counts a put-back that met something hard (dangerous operations)",
    ("cell/episode/recording.py", "EpisodeRecording.record"): "the record: true utilization, boxes lost, MuJoCo's warnings",
    ("cell/episode/judge.py", "EpisodeJudging.show_status"): "the video's text overlay (true utilization)",
    ("cell/episode/judge.py", "EpisodeJudging.judge_lost"): "judges boxes that left the source bin other than in the cup",
    ("cell/episode/judge.py", "EpisodeJudging.judge_let_go"):
        "judges a box let go touching nothing over the source bin or the shelf, that then fell",
    ("cell/episode/env.py", "PickAndPackEnv.step"): "the env's reward: the true volume fraction the step added",
    ("cell/video.py", "CellViewRenderer"): "films the scene: the packing bin's box outlines from the true geoms",
    ("cell/export.py", "scene_xml"): "`gopt-cell scene`: writes the scene as it stands (the boxes' true poses)",
    ("cell/ideal.py", "run_cycles"): "ideal sensing (tests, `bench cell`): picks and places from the truth by design",
    ("cell/ideal.py", "IdealSensing"): "ideal sensing: the pickable boxes, the grasp and the payload from the truth",
    ("cell/robot/suction.py", "Suction"):
        "the physics of the cup: its contact, the weld's force, the touched face's pose",
    ("cell/robot/force_torque.py", "WristSensor"):
        "the sensor's input, the flange's true wrench (then its noise, filter, delay)",
}
WHOLE_CLASSES = {name for _, name in ALLOWED if "." not in name and name[0].isupper()}
# what a truth read inside an allowed function may go into: the judges and recorders themselves
JUDGING_METHODS = {"carried", "show_status", "judge_lost", "judge_let_go", "record", "judge_item", "item_record"}
# the simulator (the cell and the robot's moves under physics, whose monitors judge them), the judges, the scene, configs
SIMULATOR = ("cell/sim.py", "cell/robot/execution.py", "cell/robot/picking.py", "cell/robot/placing.py",
             "cell/robot/station.py")
SKIPPED = (*SIMULATOR, "cell/ground_truth.py", "cell/failures.py", "cell/scene/", "cell/config.py",
           "cell/episode_config.py", "cell/perception_config.py")
# the noise generator's settings (perception/noise.py): the sensors' simulation, never the cell's knowledge
NOISE_FIELDS = {f.name for f in dataclasses.fields(NoiseConfig)}
DECISION_MODULES = ("cell/episode/", "cell/calibrate.py", "cell/planning/", "cell/robot/payload.py")


def cell_modules() -> list[str]:
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / "cell").rglob("*.py")
                  if not str(p.relative_to(ROOT)).startswith(SKIPPED))


def _is_truth(node: ast.AST) -> bool:
    """A read of the truth API at this node (not below it)."""
    if isinstance(node, ast.Call):
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr in TRUTH_METHODS:
            return True
        if isinstance(f, ast.Name) and f.id in TRUTH_FUNCTIONS | {m for m in TRUTH_METHODS if not m.startswith("_")}:
            return True
    if isinstance(node, ast.Attribute):
        if node.attr in TRUTH_ATTRIBUTES:
            return True
        base = node.value
        name = base.attr if isinstance(base, ast.Attribute) else base.id if isinstance(base, ast.Name) else ""
        if name in ("data", "d") and node.attr in DATA_FIELDS or name in ("model", "m") and node.attr in MODEL_FIELDS:
            return True
    return False


def _reads_truth(node: ast.AST) -> bool:
    return any(_is_truth(n) for n in ast.walk(node))


def functions(tree: ast.Module) -> dict[str, ast.AST]:
    """Top-level functions and classes' methods by qualified name (nested functions belong to
    theirs); a class whose body reads the truth outside its methods is named on its own."""
    out: dict[str, ast.AST] = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef):
            methods = [n for n in node.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
            for m in methods:
                out[f"{node.name}.{m.name}"] = m
            out[node.name] = node
    return out


def truth_readers(path: str) -> set[str]:
    """Qualified names of the functions of `path` that read the truth API; a class allowed as a
    whole (the cup's physics, the wrist sensor's input, the video) counts as one."""
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    found = set()
    for name, node in functions(tree).items():
        if isinstance(node, ast.ClassDef):
            if name in WHOLE_CLASSES and (path, name) in ALLOWED and _reads_truth(node):
                found.add(name)
        elif not ("." in name and (path, name.split(".")[0]) in ALLOWED) and _reads_truth(node):
            found.add(name)
    return found


def test_only_the_allowed_judging_and_recording_places_read_the_truth():
    found = {(path, name) for path in cell_modules() for name in truth_readers(path)}
    assert found - set(ALLOWED) == set(), "truth read outside the allowlist (judging and recording only)"
    assert set(ALLOWED) - found == set(), "an allowed place no longer reads the truth: take it off ALLOWED and the doc"


def _tainted(fn: ast.AST) -> set[str]:
    """What `fn` binds to a truth read's result, or to something computed from one: local names,
    and attributes as written (`self.false_no_fit`)."""
    tainted: set[str] = set()

    def dirty(expr: ast.AST) -> bool:
        return _reads_truth(expr) or any(_uses(n, tainted) for n in ast.walk(expr))

    def bind(target: ast.AST, value: ast.AST | None) -> None:
        if isinstance(target, (ast.Tuple, ast.List)):
            pairs = (zip(target.elts, value.elts) if isinstance(value, (ast.Tuple, ast.List))
                     and len(value.elts) == len(target.elts) else ((t, value) for t in target.elts))
            for t, v in pairs:
                bind(t, v)
        elif value is None or dirty(value):
            if isinstance(target, ast.Starred):
                target = target.value
            if isinstance(target, ast.Subscript):  # it[...] = truth: the whole container
                target = target.value
            if isinstance(target, (ast.Name, ast.Attribute)):
                tainted.add(ast.unparse(target))

    for _ in range(4):  # to a fixed point: what is computed from a tainted value is tainted
        for node in ast.walk(fn):
            if isinstance(node, ast.Assign):
                for t in node.targets:
                    bind(t, node.value)
            elif isinstance(node, (ast.AugAssign, ast.AnnAssign)) and node.value is not None:
                bind(node.target, node.value)
            elif isinstance(node, (ast.For, ast.comprehension)) and dirty(node.iter):
                bind(node.target, None)
    return tainted


def _uses(node: ast.AST, tainted: set[str]) -> bool:
    return isinstance(node, (ast.Name, ast.Attribute)) and ast.unparse(node) in tainted


def _decision_call(call: ast.Call, imported: set[str]) -> str | None:
    """The name of the decision `call` makes (the episode's, the cell's or perception's and the
    policy's own functions), or None for a judge, a recorder or a plain computation."""
    f = call.func
    if isinstance(f, ast.Attribute):
        chain, base = [f.attr], f.value
        while isinstance(base, ast.Attribute):
            chain.append(base.attr)
            base = base.value
        if isinstance(base, ast.Name) and base.id == "self":
            owner = chain[1:]
            if not owner and f.attr not in JUDGING_METHODS:
                return f"self.{f.attr}"
            if owner == ["cell"] and f.attr not in TRUTH_METHODS:
                return f"self.cell.{f.attr}"
            if owner in (["policy"], ["cameras"], ["noise"]):
                return f"self.{owner[0]}.{f.attr}"
    elif isinstance(f, ast.Name) and f.id in imported:
        return f.id
    return None


def _decision_imports(tree: ast.Module) -> set[str]:
    """Names the module imports from the cell's sensing, planning and motion, perception and the policy."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(
                ("perception", "policy", "cell.planning", "cell.robot", "cell.sim")):
            names.update(a.asname or a.name for a in node.names)
    # types, and the record's wording of MuJoCo's warnings
    return names - {"TrueBox", "Grasp", "Failure", "instability"}


def truth_leaks(tree: ast.Module, name: str) -> list[str]:
    """The decisions function `name` of `tree` makes with what it read of the truth."""
    fn = functions(tree)[name]
    tainted, imported = _tainted(fn), _decision_imports(tree)
    leaks = []
    for call in (n for n in ast.walk(fn) if isinstance(n, ast.Call)):
        what = _decision_call(call, imported)
        if what is None:
            continue
        for arg in [*call.args, *(k.value for k in call.keywords)]:
            used = {ast.unparse(n) for n in ast.walk(arg) if _uses(n, tainted)}
            if used or _reads_truth(arg):
                leaks.append(f"{what}({', '.join(sorted(used)) or ast.unparse(arg)}) at line {call.lineno}")
    return leaks


@pytest.mark.parametrize("place", sorted(ALLOWED), ids=lambda p: f"{p[0]}:{p[1]}")
def test_what_a_truth_read_returns_goes_into_no_decision(place):
    path, name = place
    # the physics and the sensor's input are the truth by nature, ideal sensing decides on it,
    # the video and the export decide nothing
    if name in WHOLE_CLASSES or name == "run_cycles" or path == "cell/export.py":
        return
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    assert not truth_leaks(tree, name), f"{name} passes the truth into a decision"


PLANTED = """
from perception.heightmap import build_heightmap

class Episode:
    def step(self, item):
        truth, told = self.cell.true_box(self.box), self.cell.payload
        error = truth.pos - self.target
        self.items.append({"error": error, "told": told.mass})
        self.carried(self.cell.put_back_force)
        self.cell.place(self.target, told, grasp=GRASP)  # the told payload is the robot's own
        {call}
"""


@pytest.mark.parametrize("call, leaks", [
    ("pass", False),
    ("self.cell.place(self.target - error)", True),  # the true pose into the motion
    ("self.plan(hm, sigmas=[e for e in error])", True),  # ... through a comprehension into planning
    ("build_heightmap(self.frames, truth.top)", True),  # ... into perception
    ("self.plan(true_heightmap(self.cell.true_boxes(), self.frame))", True),  # a truth read straight into a decision
])
def test_the_leak_check_catches_a_planted_leak(call, leaks):
    tree = ast.parse(PLANTED.replace("{call}", call))
    assert bool(truth_leaks(tree, "Episode.step")) == leaks


def _module_names(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", ["perception", "policy"])
def test_perception_and_the_policy_never_import_the_cell_or_mujoco(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = {n for n in _module_names(path) if n.split(".")[0] in ("cell", "mujoco", "dm_control", "mink")}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_cell_planning_imports_neither_the_scene_nor_the_episode():
    for path in sorted((ROOT / "cell" / "planning").rglob("*.py")):
        bad = {n for n in _module_names(path) if n != "cell.episode_config" and n.startswith(
            ("cell.sim", "cell.scene", "cell.episode", "cell.ground_truth", "cell.failures", "mujoco"))}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_no_decision_code_reads_the_noise_generators_settings():
    """The adaptive clearance sizes from the cell's calibration (`gopt-cell calibrate`), not from
    the noise profile's sigmas: no `noise.cfg`, no NoiseConfig field, no NoiseConfig."""
    paths = [p for p in cell_modules() if p.startswith(DECISION_MODULES)]
    assert "cell/episode/core.py" in paths and "cell/planning/clearance.py" in paths
    for path in paths:
        tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
        reads = [f"{ast.unparse(n)} at line {n.lineno}" for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                 and (n.attr in NOISE_FIELDS or n.attr == "cfg" and isinstance(n.value, ast.Attribute)
                      and n.value.attr == "noise")]
        reads += [f"NoiseConfig at line {n.lineno}" for n in ast.walk(tree)
                  if isinstance(n, ast.Name) and n.id == "NoiseConfig"]
        assert not reads, f"{path} reads the noise generator's settings: {reads}"


def _doc_places() -> set[tuple[str, str]]:
    """The places the doc's list names: its section's bullet lines `- `module`: `Name`` ..."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Where the loop still reads simulator truth, and why", 1)[1].split("\n## ", 1)[0]
    listed = section.split("<!-- truth-reads: begin -->", 1)[1].split("<!-- truth-reads: end -->", 1)[0]
    return {(m, n) for m, n in re.findall(r"^- `([\w/.]+\.py)`: `([\w.]+)`", listed, flags=re.M)}


def test_the_doc_lists_the_same_places():
    assert _doc_places() == set(ALLOWED)
