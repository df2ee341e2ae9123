#!/usr/bin/env bash
# Installs iceoryx2's link tunnel over Zenoh (the `iox2-link-tunnel-zenoh` command of the crate
# iceoryx2-integrations-zenoh-link-tunnel-cli, pinned) into target/iox2-link/bin, for running armrt across
# hosts (docs/distributed.md) and for tests/distributed.rs. Idempotent: quick once installed; the first
# build takes about 8 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
version=0.10.0
root=target/iox2-link
bin=$root/bin/iox2-link-tunnel-zenoh
if [ -x "$bin" ] && "$bin" --version 2>/dev/null | grep -q "$version"; then
  exit 0
fi
mkdir -p "$root"
exec 9>>"$root/.armrt-setup.lock"
flock 9
[ -x "$bin" ] && "$bin" --version 2>/dev/null | grep -q "$version" && exit 0
CARGO_TARGET_DIR="$root/build" cargo install --quiet --locked iceoryx2-integrations-zenoh-link-tunnel-cli \
  --version "$version" --root "$root"
