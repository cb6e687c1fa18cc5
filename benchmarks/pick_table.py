"""#39's table from a sweep's records: the pick side per packed box, with bootstrap standard errors.

One row per records file (one buffer and catalog each, one record per seed kept): successes,
failed pick attempts per packed box (with the last item's, which packed nothing), simulated
seconds per packed box, episodes with a box that left the source bin without the cup, boxes
the cup dropped, boxes let go touching nothing that fell (a put-back stopped over the pile),
true utilization and false no-fits. Each ratio's ± is the standard deviation
of the ratio of sums over 2000 resamples of the episodes (seed 0): 20 seeds leave 0.18 on the
failed attempts per box (docs/big-boxes.md).

    .venv/bin/python -m benchmarks.pick_table docs/big_boxes_runs/ecommerce60_87f6041.jsonl [...]
"""

from __future__ import annotations

import argparse

import numpy as np

from cell.records import LEFT_SOURCE, LET_GO_IN_AIR, read_jsonl

RESAMPLES = 2000


def _ratio(num: np.ndarray, den: np.ndarray, picks: np.ndarray) -> str:
    value = num.sum() / max(den.sum(), 1e-9)
    spread = (num[picks].sum(axis=1) / np.maximum(den[picks].sum(axis=1), 1e-9)).std()
    return f"{value:.2f} ± {spread:.2f}"


def row(path: str) -> str:
    """The table row of one records file."""
    by_seed = {r["seed"]: r for r in read_jsonl(path)}
    rs = [by_seed[s] for s in sorted(by_seed)]
    failed = np.array([sum(len(it["pick_attempts_failed"]) for it in r["items"]) for r in rs], dtype=float)
    end = np.array([len(r.get("end_pick_attempts_failed") or []) for r in rs], dtype=float)
    packed = np.array([r["items_packed"] for r in rs], dtype=float)
    sim = np.array([r["sim_s"] for r in rs], dtype=float)
    picks = np.random.default_rng(0).integers(0, len(rs), (RESAMPLES, len(rs)))
    dragged = sum(any(LEFT_SOURCE in x["detail"] for x in r["failures"]) for r in rs)
    cup = sum(1 for r in rs for x in r["failures"] if "suction" in x["detail"])
    in_air = sum(1 for r in rs for x in r["failures"] if LET_GO_IN_AIR in x["detail"])
    ok = [r for r in rs if r["success"]]
    util = 100 * np.mean([r["utilization"] for r in rs])
    util_ok = 100 * np.mean([r["utilization"] for r in ok]) if ok else float("nan")
    no_fit = sum(r["end_reason"] == "no_fit" for r in rs)
    false_no_fit = sum(bool(r.get("false_no_fit")) for r in rs)
    return (f"| {path} | {sum(r['end_reason'] == 'error' for r in rs)} | {len(ok)}/{len(rs)} | {int(packed.sum())} "
            f"| {_ratio(failed, packed, picks)} | {_ratio(failed + end, packed, picks)} | {_ratio(sim, packed, picks)} "
            f"| {dragged} | {cup} | {in_air} | {util:.1f} % / {util_ok:.1f} % | {false_no_fit} of {no_fit} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", help="episodes.jsonl files")
    args = parser.parse_args()
    print("| records | `error` | successes | packed | failed attempts / packed box | ... with the end item's "
          "| sim s / packed box | episodes with a box dragged out | boxes dropped from the cup "
          "| boxes let go touching nothing | true utilization (all / successful) | false `no_fit` |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in args.records:
        print(row(path))


if __name__ == "__main__":
    main()
