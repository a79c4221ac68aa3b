#!/usr/bin/env bash
# Create .venv with torch's CPU wheel (installed first, so pip never fetches a CUDA build) and
# the project in editable mode with its dev extra. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -e ".[dev]"
