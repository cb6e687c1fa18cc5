"""`sweep.csv`, `sweep.png` and `sweep.md`: the buffer trade-off per (buffer, noise), with 95%
intervals; `sweep.md` is the README's table, with how the failed episodes ended.

Failure rates get Wilson score intervals (sound for small counts and rates near 0 or
1); mean utilizations get a seeded percentile bootstrap, so the report is deterministic.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cell.code_identity import short_label
from cell.episode_config import ADAPTIVE, buffer_label
from cell.records import FAILURE_KINDS, LEFT_SOURCE, LET_GO_IN_AIR
from policy.files import atomic_output

Z95 = 1.959964
BOOTSTRAP_SAMPLES = 2000


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def bootstrap_mean_interval(values: Sequence[float], seed: int = 0) -> tuple[float, float]:
    if len(values) == 0:
        return (math.nan, math.nan)
    x = np.sort(np.asarray(values, dtype=float))  # sorted: the interval ignores the order workers finished in
    idx = np.random.default_rng(seed).integers(0, len(x), size=(BOOTSTRAP_SAMPLES, len(x)))
    means = x[idx].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def staging_slots(record: dict[str, Any]) -> int:
    """The slots of the episode's staging shelf (0: none, also in records before the shelf)."""
    return (record.get("staging") or {}).get("slots", 0)


def group_of(record: dict[str, Any]) -> tuple[str, str, str, int]:
    """The sweep row an episode belongs to: (policy, `+mcK,M,D` where it deliberated; noise;
    buffer label: `0.7` or `adaptive`; staging slots)."""
    policy = record["policy"] + (f"+mc{record['deliberate']}" if record.get("deliberate") else "")
    return (policy, record["noise"], buffer_label(record["buffer_cm"], record.get("buffer_mode", "per_side")),
            staging_slots(record))


def buffer_order(label: str) -> tuple[bool, float]:
    """Fixed buffers by size, then adaptive."""
    return (True, 0.0) if label == ADAPTIVE else (False, float(label))


def per_side_cm(records: Sequence[dict[str, Any]]) -> float:
    """What the buffer added to each side of a box, on average over the packed items (cm):
    B for a fixed per_side buffer, B/2 for gap, the clearance the adaptive one planned."""
    grown = [(p - m) / 2 for r in records for it in r["items"] if "planned_mm" in it
             for p, m in zip(it["planned_mm"], it["measured_mm"][:2])]
    return float(np.mean(grown)) / 10 if grown else math.nan


def commits_measured(records: Sequence[dict[str, Any]]) -> str:
    """The code the records were made by: `1a2b3c4`, `1a2b3c4+dirty`, several joined by '/'
    (sorted), `unknown` for records written before records named their commit."""
    return "/".join(sorted({short_label(r.get("commit")) for r in records}))


def row_order(policy: str, noise: str, buffer: str, staging: int) -> tuple[Any, ...]:
    return policy, noise, staging, buffer_order(buffer)


def sweep_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (policy, noise, staging slots, buffer), sorted in that order; with a staging
    shelf in any record, each row says its slots and what the shelf cost and gained against the
    row without one (`staging_costs`)."""
    groups: dict[tuple[str, str, str, int], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(group_of(r), []).append(r)
    rows = []
    for (policy, noise, buffer, _), rs in sorted(groups.items(), key=lambda kv: row_order(*kv[0])):
        n = len(rs)
        ok = [r for r in rs if r["success"]]
        failed = n - len(ok)
        uti_ok = [r["utilization"] for r in ok]
        fail_lo, fail_hi = wilson_interval(failed, n)
        uti_lo, uti_hi = bootstrap_mean_interval(uti_ok)
        placement = [r["placement_error_mm"]["mean"] for r in rs if r["placement_error_mm"]["mean"] is not None]
        placement_max = [r["placement_error_mm"]["max"] for r in rs if r["placement_error_mm"]["max"] is not None]
        row: dict[str, Any] = {
            "policy": policy, "buffer": buffer, "buffer_cm": rs[0]["buffer_cm"],
            "buffer_mode": rs[0].get("buffer_mode", "per_side"), "per_side_cm": per_side_cm(rs),
            "noise": noise, "episodes": n, "successes": len(ok),
            "success_rate": len(ok) / n, "failure_rate": failed / n,
            "failure_rate_ci_lo": fail_lo, "failure_rate_ci_hi": fail_hi,
            "utilization_mean": _mean([r["utilization"] for r in rs]),
            "utilization_success_mean": _mean(uti_ok),
            "utilization_success_ci_lo": uti_lo, "utilization_success_ci_hi": uti_hi,
            "items_packed_mean": _mean([r["items_packed"] for r in rs]),
            "placement_error_mm_mean": _mean(placement),
            "placement_error_mm_max": max(placement_max) if placement_max else math.nan,
            "plans_rejected": sum(r.get("plans_rejected", 0) for r in rs),
            "crashed": sum(1 for r in rs if r.get("error")),
            "physics_warnings": sum(sum(r.get("physics_warnings", {}).values()) for r in rs),  # MuJoCo's, all kinds
            "commit": commits_measured(rs),
            # GOPT's own count beside the truth: the planner's buffered cells over the bin's cells
            "planned_utilization_success_mean": _mean([r.get("planned_utilization", math.nan) for r in ok]),
            "false_no_fit": sum(1 for r in rs if r.get("false_no_fit")),  # ended no_fit, but it fitted the truth
            **execution_metrics(rs),
        }
        for kind in FAILURE_KINDS:
            row[f"failures_{kind}"] = sum(1 for r in rs for f in r["failures"] if f["kind"] == kind)
        rows.append(row)
    if any(r.get("staging") for r in records):
        staging_costs(rows, groups)
    return rows


def staging_costs(rows: list[dict[str, Any]], groups: dict[tuple[str, str, str, int], list[dict[str, Any]]]) -> None:
    """Each row's staging slots, its staging moves and their simulated seconds per packed box,
    and against the row of the same policy, noise and buffer without a shelf: the points of
    utilization (successful episodes) it gained and the seconds per packed box it cost."""
    for row, (key, rs) in zip(rows, sorted(groups.items(), key=lambda kv: row_order(*kv[0]))):
        placed = sum(r["items_packed"] for r in rs)
        shelves = [r.get("staging") or {} for r in rs]
        row["staging"] = key[3]
        row["staging_moves_per_box"] = sum(len(st.get("moves", [])) for st in shelves) / placed if placed else math.nan
        row["staging_s_per_box"] = sum(st.get("s", 0.0) for st in shelves) / placed if placed else math.nan
    base = {(r["policy"], r["noise"], r["buffer"]): r for r in rows if r["staging"] == 0}
    for row in rows:
        k0 = base.get((row["policy"], row["noise"], row["buffer"]))
        row["utilization_gain_pts"] = math.nan if k0 is None else 100 * (row["utilization_success_mean"] - k0["utilization_success_mean"])
        row["cycle_s_cost_per_box"] = math.nan if k0 is None else row["cycle_s"] - k0["cycle_s"]


def execution_metrics(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Beside RoboBPP's Execution level: collapsed placements (an earlier box moved or tilted
    past the limits) per placement, dangerous carrying moves per carrying move, both in %;
    the TCP's path and simulated seconds per packed box; the mean decision time."""
    placed = sum(r["items_packed"] for r in records)
    moves = sum(r.get("carrying_moves", 0) for r in records)
    packed = [r for r in records if r["items_packed"]]
    return {
        "collapsed_pct": 100 * sum(r.get("collapsed", 0) for r in records) / placed if placed else math.nan,
        "dangerous_ops_pct": 100 * sum(r.get("dangerous_ops", 0) for r in records) / moves if moves else math.nan,
        "trajectory_m_per_box": sum(r.get("trajectory_m", math.nan) for r in packed) / placed if placed else math.nan,
        "cycle_s": sum(r["sim_s"] for r in packed) / placed if placed else math.nan,
        "decision_ms_mean": _mean([r["decision_ms"] for r in packed if r.get("decision_ms") is not None]),
    }


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> None:
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows({k: _fmt(v) for k, v in row.items()} for row in rows)


def write_plot(rows: Sequence[dict[str, Any]], path: str | Path) -> None:
    """Left: utilization of successful episodes; right: failure rate; one line per noise
    profile (and policy, where the sweep has several; and staging shelf, where it has one)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_u, ax_f) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    policies = sorted({r["policy"] for r in rows})
    for policy, noise, staging in sorted({(r["policy"], r["noise"], r.get("staging")) for r in rows}, key=str):
        mine = [r for r in rows if (r["policy"], r["noise"], r.get("staging")) == (policy, noise, staging)]
        rs = sorted((r for r in mine if r["buffer"] != ADAPTIVE), key=lambda r: r["buffer_cm"])
        b = [r["buffer_cm"] for r in rs]
        label = (noise if len(policies) == 1 else f"{policy}, {noise}") + ("" if staging is None else f", staging {staging}")
        line, = ax_u.plot(b, [100 * r["utilization_success_mean"] for r in rs], "o-", label=label)
        ax_u.fill_between(b, [100 * r["utilization_success_ci_lo"] for r in rs],
                          [100 * r["utilization_success_ci_hi"] for r in rs], color=line.get_color(), alpha=0.2)
        ax_f.plot(b, [100 * r["failure_rate"] for r in rs], "o-", color=line.get_color(), label=label)
        ax_f.fill_between(b, [100 * r["failure_rate_ci_lo"] for r in rs],
                          [100 * r["failure_rate_ci_hi"] for r in rs], color=line.get_color(), alpha=0.2)
        # adaptive: a star at the clearance it planned per side on average
        for r in (r for r in mine if r["buffer"] == ADAPTIVE):
            kw = dict(marker="*", markersize=14, color=line.get_color(), markeredgecolor="black", linestyle="none")
            ax_u.errorbar([r["per_side_cm"]], [100 * r["utilization_success_mean"]], label=f"{label}, adaptive",
                          yerr=[[100 * (r["utilization_success_mean"] - r["utilization_success_ci_lo"])],
                                [100 * (r["utilization_success_ci_hi"] - r["utilization_success_mean"])]], **kw)
            ax_f.plot([r["per_side_cm"]], [100 * r["failure_rate"]], label=f"{label}, adaptive", **kw)
    modes = sorted({r.get("buffer_mode", "per_side") for r in rows} - {ADAPTIVE})
    xlabel = "buffer (cm, " + " / ".join(["per side" if m == "per_side" else "gap between boxes" for m in modes]
                                         + (["adaptive: its mean per side"] if ADAPTIVE in {r["buffer"] for r in rows} else [])) + ")"
    ax_u.set(xlabel=xlabel, ylabel="utilization, successful episodes (%)", title="Utilization (95% bootstrap CI)")
    ax_f.set(xlabel=xlabel, ylabel="failed episodes (%)", ylim=(-2, 102), title="Failure rate (95% Wilson CI)")
    for ax in (ax_u, ax_f):
        ax.grid(alpha=0.3)
        ax.legend(title="noise" if len(policies) == 1 else "policy, noise")
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- how episodes ended

PICK_SIDE = "pick"
PLACEMENT = "placement"


def _collision_target(detail: str) -> str:
    """'carried box pressed against packing_bin/wall_front with 319 N' -> 'wall'."""
    m = re.search(r"against (\S+)", detail)
    target = m.group(1) if m else ""
    if "wall" in target:
        return "wall"
    if "floor" in target:
        return "floor"
    return "placed-box" if target.startswith("box_") else target or "unknown"


def episode_end(record: dict[str, Any]) -> tuple[str, str] | None:
    """(side, label) of a non-successful episode, None for a success. The first failure decides:
    a drop, or an IK failure putting a box back, is the pick side (the buffer cannot help it);
    any other failure is the placement's; an `unpickable` end is the pick side."""
    if record["success"]:
        return None
    if not record["failures"]:
        return PICK_SIDE, record["end_reason"]
    first = record["failures"][0]
    kind, detail = first["kind"], first["detail"]
    if kind == "dropped":
        if detail.startswith("pick:"):
            return PICK_SIDE, "dropped in the pick"
        if detail.startswith("put back:"):
            return PICK_SIDE, "dropped putting a box back"
        if LEFT_SOURCE in detail:
            return PICK_SIDE, "dropped (a box off the heap)"
        if LET_GO_IN_AIR in detail:
            return PICK_SIDE, "let go over the pile"
        return PICK_SIDE, "dropped while carried"
    if kind == "ik" and detail.startswith("put back:"):
        return PICK_SIDE, "ik putting a box back"
    if kind == "collision":
        return PLACEMENT, f"{_collision_target(detail)} collision"
    return PLACEMENT, kind


def _count_labels(labels: list[str]) -> str:
    """['unpickable', 'toppled', 'unpickable'] -> 'unpickable x2, toppled'."""
    counts = sorted(Counter(labels).items(), key=lambda kv: (-kv[1], kv[0]))
    return ", ".join(label if n == 1 else f"{label} x{n}" for label, n in counts)


def markdown_table(rows: Sequence[dict[str, Any]], records: Sequence[dict[str, Any]]) -> str:
    """The README's sweep table: one line per row of `sweep_rows(records)`."""
    ends: dict[tuple[str, str, str, int], dict[str, list[str]]] = {}
    for r in records:
        end = episode_end(r)
        if end is not None:
            ends.setdefault(group_of(r), {}).setdefault(end[0], []).append(end[1])

    def pct(v: float) -> str:
        return "-" if math.isnan(v) else f"{100 * v:.1f}%"

    shelf = any("staging" in row for row in rows)
    lines = [
        "| policy | noise | buffer (cm) |" + (" staging slots |" if shelf else "") + " successes | utilization, successful (95% CI) | all episodes | items "
        "| episodes ended by a placement failure (its first kind) | pick-side ends | placement error mm mean / max "
        "| plans rejected | physics warnings | planned cells, successful | false no-fit | collapsed / dangerous % "
        "| cycle s |" + (" staging s per box | utilization gain (points) | cycle s cost per box |" if shelf else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|---|---|" if shelf else ""),
    ]
    for row in sorted(rows, key=lambda r: (r["policy"], r["noise"] != "nominal", r["noise"], r.get("staging", 0),
                                           buffer_order(r["buffer"]))):
        side = ends.get((row["policy"], row["noise"], row["buffer"], row.get("staging", 0)), {})
        placement = side.get(PLACEMENT, [])
        ci = row["utilization_success_ci_lo"], row["utilization_success_ci_hi"]
        uti = pct(row["utilization_success_mean"])
        if not math.isnan(ci[0]):
            uti += f" ({100 * ci[0]:.1f}-{100 * ci[1]:.1f})"
        staged = "" if not shelf else f" {row['staging']} |"
        costs = "" if not shelf else (f" {_num(row['staging_s_per_box'], '.1f')} | {_num(row['utilization_gain_pts'], '+.1f')} "
                                      f"| {_num(row['cycle_s_cost_per_box'], '+.1f')} |")
        lines.append(
            f"| {row['policy']} | {row['noise']} | {row['buffer']} |{staged} {row['successes']}/{row['episodes']} | {uti} "
            f"| {pct(row['utilization_mean'])} | {row['items_packed_mean']:.1f} "
            f"| {len(placement)}{f' ({_count_labels(placement)})' if placement else ''} "
            f"| {_count_labels(side.get(PICK_SIDE, [])) or 0} "
            f"| {row['placement_error_mm_mean']:.2f} / {row['placement_error_mm_max']:.1f} | {row['plans_rejected']} "
            f"| {row['physics_warnings']} | {pct(row['planned_utilization_success_mean'])} | {row['false_no_fit']} "
            f"| {_num(row['collapsed_pct'], '.1f')} / {_num(row['dangerous_ops_pct'], '.1f')} | {_num(row['cycle_s'], '.1f')} |"
            + costs
        )
    return "\n".join(lines) + "\n"


def _num(value: float, fmt: str) -> str:
    return "-" if math.isnan(value) else format(value, fmt)


def write_markdown(rows: Sequence[dict[str, Any]], records: Sequence[dict[str, Any]], path: str | Path) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(markdown_table(rows, records) + f"\nMeasured with the code at {commit_line(records)}.\n")


def commit_line(records: Sequence[dict[str, Any]]) -> str:
    """`commit 1a2b3c4 (gopt-cell 0.1.0)`, `commits 1a2b3c4/5d6e7f8+dirty (...)`: what sweep.md says it measured."""
    commits = commits_measured(records)
    versions = sorted({str(r["commit"]["version"]) for r in records if (r.get("commit") or {}).get("version")})
    shown = f" (gopt-cell {'/'.join(versions)})" if versions else ""
    return f"{'commits' if '/' in commits else 'commit'} {commits}{shown}"
