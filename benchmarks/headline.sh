#!/usr/bin/env bash
# Every headline figure of the README at one commit, one command after another (about 80 min on
# 2 cores): run from the repository root of a clean checkout of that commit.
#
#     bash benchmarks/headline.sh runs/headline
#
# OUT/commit.txt names the commit and the time; OUT/progress.txt the step under way. Each step
# writes its own folder, as the docs that quote it name: the e-commerce catalog on 60 seeds and
# its 40 mm cup on 20 (docs/big-boxes.md), the main job, the paper cell and the default cell's
# 100 episodes (docs/judge.md, docs/bin-map.md), the default catalog's seeds 50-59 (big-boxes.md's
# retail row, with the default cell's 0.7 cm seeds 0-49), the staging shelf (docs/staging.md),
# the adaptive buffer and the 5-buffer sweep (both reuse the default cell's episodes), and the
# benches (docs/profile.md).
set -euo pipefail
OUT=${1:?usage: bash benchmarks/headline.sh OUT_DIR}
export MUJOCO_GL=egl
G=".venv/bin/python -m cell"
mkdir -p "$OUT"
{ git log --oneline -1; git status --short | head; date; } > "$OUT/commit.txt"
step() { echo "$1 $(date)" >> "$OUT/progress.txt"; }
step ecommerce
$G sweep --buffers 0.7 --noise nominal --episodes 60 --seed 0 --workers 2 --catalog ecommerce --out "$OUT/ecommerce" > "$OUT/ecommerce.log" 2>&1
step demo
$G run --episodes 1 --video --out "$OUT/demo" --json > "$OUT/demo.log" 2>&1
step paper
$G sweep --cell paper --buffers 0,0.7 --noise nominal --episodes 20 --workers 2 --out "$OUT/paper" > "$OUT/paper.log" 2>&1
step default
$G sweep --buffers 0,0.7 --noise nominal --episodes 50 --workers 2 --out "$OUT/default" > "$OUT/default.log" 2>&1
step retail50
$G sweep --buffers 0.7 --noise nominal --episodes 10 --seed 50 --workers 2 --out "$OUT/retail50" > "$OUT/retail50.log" 2>&1
step staging
$G sweep --cell paper --buffers 0.7 --staging 1,3 --noise nominal --episodes 20 --workers 2 --out "$OUT/staging" > "$OUT/staging.log" 2>&1
step adaptive
mkdir -p "$OUT/adaptive" && cp "$OUT/default/episodes.jsonl" "$OUT/adaptive/episodes.jsonl"
$G sweep --buffers 0.7,adaptive --noise nominal,high --episodes 20 --workers 2 --out "$OUT/adaptive" > "$OUT/adaptive.log" 2>&1
step sweep5
mkdir -p "$OUT/sweep5" && cp "$OUT/default/episodes.jsonl" "$OUT/sweep5/episodes.jsonl"
$G sweep --buffers 0,0.35,0.7,1.05,1.4 --noise nominal --episodes 20 --workers 2 --out "$OUT/sweep5" > "$OUT/sweep5.log" 2>&1
step ecommerce40
printf '[suction]\nfit_cup = false\n' > "$OUT/cup40.toml"
$G sweep --buffers 0.7 --noise nominal --episodes 20 --seed 0 --workers 2 --catalog ecommerce --config "$OUT/cup40.toml" --out "$OUT/ecommerce40" > "$OUT/ecommerce40.log" 2>&1
step bench
$G bench episode --episodes 1 --seed 0 --noise nominal --json > "$OUT/bench.log" 2>&1
$G bench video --json > "$OUT/bench_video.log" 2>&1
step done
