"""The per-episode JSONL record (SPEC §7), its crash-safe writer and the run summary.

An episode's record is one JSON object on one line of `episodes.jsonl`. Lines are
appended with a single `write` followed by `fsync`, so a run killed at any moment
leaves only complete lines; a torn tail (a line without its newline, possible only if
the machine itself died mid-write) is cut off the next time the file is opened for
appending, so every line a reader sees is whole and earlier lines are never touched.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from cell.code_identity import code_identity
from cell.planning.calibration import calibration_provenance
from policy.errors import InputError

# set_down: the box, still in the hand, found no support or met something above the plan twice
FAILURE_KINDS = ("collision", "toppled", "displaced", "outside", "misplaced", "dropped", "set_down", "ik")
# a `dropped` failure's detail names a box that left the source bin other than in the cup (a drag) so
LEFT_SOURCE = "left the source bin without the cup"
# ... and so one let go over the source bin or the shelf that fell before it touched anything
LET_GO_IN_AIR = "let go touching nothing"
# Fields that measure the host machine rather than the episode: the only ones allowed
# to differ between two runs of the same seed and config.
TIMING_FIELDS = ("wall_s", "setup_s", "decision_ms")


@dataclass(frozen=True)
class Failure:
    item: int | None  # index of the item being handled when it was detected
    kind: str  # one of FAILURE_KINDS
    detail: str

    def __post_init__(self) -> None:
        if self.kind not in FAILURE_KINDS:
            raise ValueError(f"unknown failure kind {self.kind!r}")


@dataclass(frozen=True)
class Stat:
    """Mean and max of a set of non-negative errors; None when there was nothing to measure."""

    mean: float | None
    max: float | None

    @classmethod
    def of(cls, values: Iterable[float]) -> "Stat":
        vals = [float(v) for v in values]
        if not vals:
            return cls(None, None)
        return cls(round(sum(vals) / len(vals), 4), round(max(vals), 4))


@dataclass
class EpisodeRecord:
    """One episode, as written to `episodes.jsonl` (SPEC §7 fields first, then extras)."""

    episode: int
    seed: int
    policy: str
    buffer_cm: float
    noise: str
    items_packed: int = 0
    utilization: float = 0.0  # true box volume fully inside the bin / bin volume
    success: bool = False
    failures: list[Failure] = field(default_factory=list)
    placement_error_mm: Stat = Stat(None, None)
    dim_error_mm: Stat = Stat(None, None)
    heightmap_error_mm: Stat = Stat(None, None)
    wall_s: float = 0.0
    sim_s: float = 0.0
    # what made it
    buffer_mode: str = "per_side"  # how the buffer inflates a footprint (cell.episode_config.BUFFER_MODES)
    checkpoint_sha256: str = ""  # of the policy's weights file as loaded ("" for a heuristic)
    catalog: str = ""  # the box catalog the pile was drawn from
    catalog_sha256: str = ""
    cell_preset: str = ""  # the shipped cell preset, "default" for the default cell
    deliberate: str = ""  # the deliberation budget "K,M,D[,P]" over the policy's choices, "" for none
    # the calibration the adaptive clearance sized from (cell.planning.calibration): {"file": ..., "sha256": ...}
    # (a shipped file named from the package root), "" for a fixed buffer
    calibration: dict[str, str] | str = ""
    # every cell parameter that differs from the default cell's (the preset's and a --config
    # file's alike; the episode table aside, the fields above state it), dotted path -> value
    config_changes: dict[str, Any] = field(default_factory=dict)
    # the code that ran it (cell.code_identity): package version, git commit, dirty flag; {} in
    # records written before the field
    commit: dict[str, Any] = field(default_factory=dict)
    # extras
    key: str = ""  # identity of (cell config, episode config, weights, catalog): what a resumed sweep skips
    planned_utilization: float = 0.0  # what the plan believed it packed (measured dims)
    discretization_loss: float = 0.0  # bin fraction lost rounding inflated footprints up to cells
    boxes_lost: int = 0  # boxes that ended in neither bin (fell off the heap over the source rim, dropped)
    # boxes the pile's drop left outside the source bin before the robot moved (not lost by it)
    boxes_outside_at_start: int = 0
    # max_items | source_empty | no_fit | no_stable_fit | failure | unpickable | unmeasurable | no_heightmap | error
    end_reason: str = ""
    plans_rejected: int = 0  # the policy's choices the cell's checks (support, clearance) vetoed, over all items
    # the station's check on the empty cup (perception.station_check): {} when off, else the
    # error it took out (shift mm, tilt mm per m) or why it could not see the lip
    station_check: dict[str, Any] = field(default_factory=dict)
    end_detail: str = ""  # what perception or the cell said, for the reasons that need it
    # the failed pick attempts of the item the episode ended on before placing it (as
    # `items[].pick_attempts_failed`: an `unpickable` end's attempts, or those before a box that
    # found no fit); [] where the last item was placed
    end_pick_attempts_failed: list[dict[str, str]] = field(default_factory=list)
    # MuJoCo's warnings in the episode by kind, only those that fired (cell.sim.Cell.physics_warnings);
    # records written before the field read as {}
    physics_warnings: dict[str, int] = field(default_factory=dict)
    setup_s: float = 0.0  # wall time of building the cell (scene, pile drop, IK seeds), part of wall_s
    decision_ms: float | None = None  # mean planning latency (PG + policy), host-dependent
    # execution metrics, beside RoboBPP's Execution level: placements after which an earlier box
    # had moved or tilted past the limits, carrying moves (placements, put-backs) whose box met
    # anything harder than `judge.dangerous_force_n` without failing, of all carrying moves,
    # the TCP's path (m) and simulated seconds per packed box
    # where the episode ended no_fit: whether the item fitted the true surface (the bin's true
    # heightmap, the same buffered cells and the policy's feasibility rule), i.e. the map, not the
    # bin, was full; None for every other end
    false_no_fit: bool | None = None
    collapsed: int = 0
    dangerous_ops: int = 0
    carrying_moves: int = 0
    trajectory_m: float = 0.0
    cycle_s: float | None = None
    # the staging shelf (cell.staging): {"slots", "moves" (each with its simulated seconds "s"),
    # "s" (all of them), "left" (boxes still on the shelf)}; None for a cell without one
    staging: dict[str, Any] | None = None
    items: list[dict[str, Any]] = field(default_factory=list)  # per-item details
    error: str | None = None  # set when the episode crashed; the record is kept, not lost

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def provenance(cell_config: Any, cfg: Any, checkpoint_sha256: str) -> dict[str, Any]:
    """What made an episode, as its record states it: buffer mode, deliberation, weights,
    catalog, preset, every cell parameter set away from the default cell, the code
    (`commit`: version, git commit, dirty flag) and the adaptive clearance's calibration file
    (`calibration`: its name and sha256). The sweep key hashes all of it."""

    catalog = cell_config.pile.load_catalog()
    changes = {k: v for k, v in changed_fields(cell_config, type(cell_config)()).items()
               if not k.startswith("episode.") and k != "preset"}
    return {"buffer_mode": cfg.buffer_mode, "deliberate": cfg.deliberate, "checkpoint_sha256": checkpoint_sha256,
            "catalog": catalog.name, "catalog_sha256": catalog.sha256, "cell_preset": cell_config.preset or "default",
            "config_changes": changes, "commit": code_identity(),
            "calibration": calibration_provenance(cell_config, cfg)}


def changed_fields(config: Any, default: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted path -> value of every dataclass field of `config` that differs from `default`'s."""
    if not (dataclasses.is_dataclass(config) and type(config) is type(default)):
        return {} if config == default else {prefix.rstrip("."): _jsonable(config)}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        out.update(changed_fields(getattr(config, f.name), getattr(default, f.name), f"{prefix}{f.name}."))
    return out


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    return list(value) if isinstance(value, tuple) else value


def crash_record(episode: int, cfg: Any, key: str, error: str, made_by: dict[str, Any]) -> EpisodeRecord:
    """The record of an episode that raised: failed, with its error, so sweeps go on."""
    return EpisodeRecord(
        episode=episode, seed=cfg.seed, policy=cfg.policy, buffer_cm=cfg.buffer_cm, noise=cfg.noise,
        key=key, end_reason="error", error=error, **made_by,
    )


def without_timings(record: dict[str, Any]) -> dict[str, Any]:
    """The record minus host-dependent timings (per item too): equal for equal seed and config."""
    out = {k: v for k, v in record.items() if k not in TIMING_FIELDS}
    if "items" in out:
        out["items"] = [without_timings(item) for item in out["items"]]
    return out


def _encode(record: dict[str, Any]) -> bytes:
    return (json.dumps(record, sort_keys=True, allow_nan=False) + "\n").encode()


class JsonlAppender:
    """Append-only JSONL file; each `append` is one `write` + `fsync` of a whole line."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        _cut_torn_tail(self.path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, record: dict[str, Any]) -> None:
        data = _encode(record)
        written = os.write(self._fd, data)
        if written != len(data):  # only a full disk does this; cut the torn line off
            os.ftruncate(self._fd, os.lseek(self._fd, 0, os.SEEK_END) - written)
            raise OSError(f"short write to {self.path} ({written} of {len(data)} bytes)")
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> "JsonlAppender":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _cut_torn_tail(path: Path) -> None:
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as f:
        data = f.read()
        if data.endswith(b"\n"):
            return
        f.truncate(data.rfind(b"\n") + 1)
        f.flush()
        os.fsync(f.fileno())


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """The complete records in `path` (none if it does not exist); a torn tail is ignored.

    InputError, naming the line, for a line that is not JSON or not a record (an object with
    a string `key`, what resume matches on); nothing is written, so the file stays as it is.
    """
    path = Path(path)
    if not path.exists():
        return []
    try:
        lines = path.read_bytes().split(b"\n")[:-1]  # the piece after the last \n is torn
    except OSError as exc:
        raise InputError(f"cannot read earlier results in {path}: {exc}") from None
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
            raise InputError(f"cannot read earlier results in {path}, line {number}: {exc}") from None
        if not isinstance(record, dict) or not isinstance(record.get("key"), str):
            shown = line[:60].decode(errors="replace")
            raise InputError(f"earlier results in {path}, line {number}: not an episode record "
                             f"(a JSON object with a \"key\"): {shown}")
        records.append(record)
    return records


def _mean(values: Sequence[float]) -> float | None:
    return round(sum(values) / len(values), 6) if values else None


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The `--json` summary of SPEC §7 over a set of episode records."""
    items = sum(r["items_packed"] for r in records)
    placement = [r["placement_error_mm"]["mean"] for r in records]
    return {
        "episodes": len(records),
        "success_rate": _mean([float(r["success"]) for r in records]),
        "utilization_mean": _mean([r["utilization"] for r in records]),
        "utilization_success_mean": _mean([r["utilization"] for r in records if r["success"]]),
        "items_packed_mean": _mean([r["items_packed"] for r in records]),
        "placement_error_mm_mean": _mean([p for p in placement if p is not None]),
        "wall_s_per_item": round(sum(r["wall_s"] for r in records) / items, 4) if items else None,
        "sim_s_per_item": round(sum(r["sim_s"] for r in records) / items, 4) if items else None,
        "failures": failure_counts(records),
        "end_reasons": dict(sorted(Counter(r["end_reason"] for r in records).items())),
        "errors": sum(1 for r in records if r.get("error")),
    }


def failure_counts(records: Iterable[dict[str, Any]]) -> dict[str, int]:
    counts = dict.fromkeys(FAILURE_KINDS, 0)
    for r in records:
        for f in r["failures"]:
            counts[f["kind"]] += 1
    return counts


def format_summary(summary: dict[str, Any]) -> str:
    """A one-screen text version of `summarize` for people."""

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.1f}%"

    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

    fails = ", ".join(f"{k} {v}" for k, v in summary["failures"].items() if v) or "none"
    return "\n".join([
        f"episodes            {summary['episodes']}  (crashed: {summary['errors']})",
        f"success rate        {pct(summary['success_rate'])}",
        f"utilization         {pct(summary['utilization_mean'])} all, "
        f"{pct(summary['utilization_success_mean'])} successful",
        f"items packed        {num(summary['items_packed_mean'], '.1f')} per episode",
        f"placement error     {num(summary['placement_error_mm_mean'], '.2f')} mm mean",
        f"failures            {fails}",
        f"episodes ended by   {', '.join(f'{k} {v}' for k, v in summary['end_reasons'].items())}",
        f"time per item       {num(summary['wall_s_per_item'], '.2f')} s wall, "
        f"{num(summary['sim_s_per_item'], '.2f')} s simulated",
    ])




def check_out_dir(path: str | Path) -> Path:
    """InputError unless `path` is, or can be created as, a writable folder; creates nothing.

    Called before any work starts, so a bad `--out` fails at once and leaves nothing.
    """
    path = Path(path)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"output folder {path} is not usable: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"output folder {path} is not writable")
    return path


def make_out_dir(path: str | Path) -> Path:
    path = check_out_dir(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {path}: {exc.strerror}") from None
    return path
