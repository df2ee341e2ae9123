#!/usr/bin/env bash
# The project's test command: formatting, lints, then every unit, property and integration test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-python.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
cargo test --workspace --release
