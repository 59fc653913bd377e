#!/usr/bin/env bash
# Installs the package with its test extras into the active Python and runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet ".[test]"
cargo test --release
python -m pytest -q
