#!/usr/bin/env bash
# Installs the package with its test and dev extras into the active Python, then runs every check CI
# runs: formatting, lints and types (Rust and Python), the stub against the compiled module, the Rust
# tests in debug (so debug assertions fire), the benchmarks and examples compiled, the check that
# docs/performance.md is what its recorded run gives, and pytest on two worker processes.
set -euo pipefail
cd "$(dirname "$0")/.."

# The install builds the extension in the release profile (target/release: fat LTO, one codegen unit,
# mostly one core at its end) while the Rust checks build in the dev profile (target/debug) beside it:
# cargo locks each profile's directory apart, so the two share the machine's cores instead of waiting.
python -m pip install --quiet ".[test,dev]" &
install=$!
# Whatever happens below, the script does not leave the install running behind it.
trap 'wait "$install" 2>/dev/null || true' EXIT

cargo fmt --all -- --check
cargo clippy --all-targets --features python -- -D warnings
cargo test
# That the benchmarks and examples build, in the dev profile `cargo test` already compiled the crate
# in (`cargo bench --no-run` would build them again with the bench profile's whole-program LTO).
cargo build --benches --examples

wait "$install"
ruff check python tests benches examples scripts
mypy
# The installed package, not the source tree: stubtest checks the compiled module the wheel holds.
(cd /tmp && python -m mypy.stubtest regiontrack._core)
python scripts/performance_doc.py --check
# pytest-xdist: the tests spread over two processes; a test file's module fixtures are built once in
# each process that runs tests of that file.
python -m pytest -q -n 2
