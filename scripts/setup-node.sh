#!/usr/bin/env bash
# Installs the pinned npm packages of tests/live_client (Foxglove's own WebSocket protocol client and ROS 2
# message reader, for tests/live_view.rs, and its MCAP readers, for tests/log_readers.rs) with `npm ci`
# (idempotent; quick when up to date).
set -euo pipefail
cd "$(dirname "$0")/../tests/live_client"
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "setup-node.sh: node and npm are needed for the live-view and log-reader tests; on Debian/Ubuntu: apt-get install nodejs npm" >&2
  exit 1
fi
exec 9>>.armrt-setup.lock
flock 9
stamp=node_modules/.armrt-lock
if ! cmp -s package-lock.json "$stamp" 2>/dev/null; then
  npm ci --no-audit --no-fund --loglevel=error
  cp package-lock.json "$stamp"
fi
