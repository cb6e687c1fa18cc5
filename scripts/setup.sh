#!/usr/bin/env bash
# One-time set-up on a fresh machine: a venv in .venv with the project and its dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
# torch pinned: 2.13.0 is the CPU build (an unpinned torch pulls a large CUDA build).
.venv/bin/pip install -q torch==2.13.0
.venv/bin/pip install -q -e '.[dev,ray]'
# numba compiles a kernel the first time it runs and caches it beside its module (cache=True):
# run each kernel once now, so that no first episode, evaluation or training compiles
# (docs/profile.md). The episode renders; where this machine cannot, the rest still compiles.
.venv/bin/gopt-cell bench episode --max-items 1 > /dev/null \
    || echo "setup.sh: the episode's kernels compile in the first episode instead (rendering failed above)" >&2
.venv/bin/gopt-cell eval --policy bestfit --instances 2 > /dev/null
.venv/bin/gopt-cell eval --policy gopt --deliberate 2,2,2 --instances 1 > /dev/null
.venv/bin/gopt-cell bench env --num-envs 2 --seconds 0.1 > /dev/null
