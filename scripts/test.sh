#!/usr/bin/env bash
# The project's test command: formatting, lints, then every unit, property and integration test.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-python.sh
scripts/setup-node.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets -- -D warnings
# Four test threads: the integration tests run three processes each, and the machine has two cores.
cargo test --workspace --release -- --test-threads=4
