#!/usr/bin/env bash
# One-time set-up on a fresh machine: a venv in .venv with the project and its dependencies.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
# torch pinned: 2.13.0 is the CPU build (an unpinned torch pulls a large CUDA build).
.venv/bin/pip install -q torch==2.13.0
.venv/bin/pip install -q -e '.[dev,ray]'
