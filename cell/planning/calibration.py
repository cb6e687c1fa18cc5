"""The cell's calibration of its own errors: what `gopt-cell calibrate` measured, as a TOML file.

The adaptive clearance (`cell.planning.clearance.side_sigmas`) sizes each side's margin from
these sigmas, never from the noise generator's settings. The shipped files
(`cell/calibrations/<cell>_<noise>.toml`, made by `gopt-cell calibrate`) are taken when no
file is given (`--calibration FILE`, `[clearance] calibration`) by the cell preset's name
(`default` for the default cell) and the noise profile's name, what the operator told the
cell. A file that is missing, unreadable or holds a bad value is one line of InputError.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from policy.bounds import check_fields, read_toml, within
from policy.errors import InputError
from policy.files import sha256_file

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "calibrations"
PACKAGE_ROOT = SHIPPED_DIR.parent.parent  # records name a shipped file from here (machine-independent)
SECTION = "sigmas"
CALIBRATION_SEED = 1000  # `gopt-cell calibrate`'s episodes: seeds from here (apart from those the tables measure)
CYCLES_PER_EPISODE = 10  # placements per episode: a new pile, a new draw of every camera's calibration


@dataclass(frozen=True)
class Calibration:
    """One sigma of each error the cell measured (the `[sigmas]` table)."""

    # per axis: where a placed box settled, as the packing camera saw it, against the target
    # (the arm, the in-hand offset left after the station's check, the release), the looks'
    # own noise taken out
    placed_centre_mm: float = within(0.0, "[0, 50]")
    placed_yaw_deg: float = within(0.0, "[0, 45]")  # the placed box's yaw against the commanded one, likewise
    # the station camera's calibration error seen on the empty cup, per axis across it: its
    # part at the camera (shift) and its growth with the distance (tilt, a rotation): the
    # in-hand offset's error where the station's check is off or failed
    station_shift_mm: float = within(0.0, "[0, 100]")
    station_tilt_mm_per_m: float = within(0.0, "[0, 1000]")
    station_checked: bool = True  # the placed errors were measured with the station's check on
    placements_seen: int = within(0, "[0, 1000000]")  # samples behind the estimate
    repeat_views: int = within(0, "[0, 1000000]")
    station_checks: int = within(0, "[0, 1000000]")

    def __post_init__(self) -> None:
        check_fields(self, SECTION)

    def offset_unchecked_m(self, camera_distance_m: float) -> float:
        """One sigma (m, per axis) of the in-hand offset's error without the station's check."""
        return 1e-3 * float((self.station_shift_mm**2 + (camera_distance_m * self.station_tilt_mm_per_m) ** 2) ** 0.5)


def shipped_path(preset: str, noise: str) -> Path:
    return SHIPPED_DIR / f"{preset or 'default'}_{noise}.toml"


def shipped_names() -> list[str]:
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.toml"))


def calibration_path(calibration: str, preset: str, noise: str) -> Path:
    """The file an adaptive episode reads: `calibration` when given, else the shipped one of
    the cell preset and the noise profile (InputError if there is none)."""
    if calibration:
        return Path(calibration)
    path = shipped_path(preset, noise)
    if not path.is_file():
        raise InputError(f"no shipped calibration for the {preset or 'default'} cell under noise {noise!r} "
                         f"(shipped: {', '.join(shipped_names()) or 'none'}); make one with "
                         f"`gopt-cell calibrate --out FILE.toml` and give it with --calibration FILE")
    return path


def load_calibration(path: str | Path) -> Calibration:
    """The calibration in `path`; InputError (one line) when it cannot be used."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"calibration {path} is not a file")
    try:
        data = read_toml(path)
    except InputError as exc:  # its wording names a config
        raise InputError(f"calibration {path}: {str(exc).replace(f'config {path} ', '')}") from None
    table = data.get(SECTION)
    if not isinstance(table, dict):
        raise InputError(f"calibration {path} has no [{SECTION}] table (made by `gopt-cell calibrate`)")
    known = {f.name for f in dataclasses.fields(Calibration)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"calibration {path}: unknown key(s) {', '.join(unknown)} in [{SECTION}]")
    missing = sorted(known - set(table))
    if missing:
        raise InputError(f"calibration {path}: missing {', '.join(missing)} in [{SECTION}]")
    try:
        return Calibration(**table)
    except InputError as exc:
        raise InputError(f"calibration {path}: {exc}") from None


def describe(path: Path) -> str:
    """How a record names the file: from the package root for a shipped one, else as given."""
    resolved = path.resolve()
    if resolved.is_relative_to(SHIPPED_DIR):
        return str(resolved.relative_to(PACKAGE_ROOT))
    return str(path)


def calibration_provenance(cell_config: Any, cfg: Any) -> dict[str, str] | str:
    """What a record says of the calibration the adaptive clearance used (`cell_config`, a
    `CellConfig`; `cfg`, its `EpisodeConfig`): {"file", "sha256"}, or "" for a fixed buffer."""
    if cfg.buffer_mode != "adaptive":
        return ""
    path = calibration_path(cell_config.clearance.calibration, cell_config.preset, cfg.noise)
    load_calibration(path)
    return {"file": describe(path), "sha256": sha256_file(path)}


def to_toml(cal: Calibration, header: str) -> str:
    """The file `gopt-cell calibrate` writes: `header` (comment lines), then `[sigmas]`."""
    lines = [header.rstrip("\n"), f"[{SECTION}]"]
    for f in dataclasses.fields(Calibration):
        v = getattr(cal, f.name)
        lines.append(f"{f.name} = {str(v).lower() if isinstance(v, bool) else repr(v)}")
    return "\n".join(lines) + "\n"
