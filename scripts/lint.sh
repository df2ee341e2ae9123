#!/usr/bin/env bash
# The project's lint gate, for contributors and CI (.ci/run runs it before scripts/test.sh): formatting, and
# clippy on every target and feature with warnings as errors. Not part of scripts/test.sh, whose job is to
# show that armrt works here: clippy checks every dependency again (~4 min of a first run on 2 vCPUs) and
# proves nothing about the machine.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
# --release: its build scripts and proc macros are then the ones the release build uses, built once (zstd's
# and ring's C code, bindgen for iceoryx2, serde's derive...).
cargo clippy --workspace --all-targets --all-features --release -- -D warnings
