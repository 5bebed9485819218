#!/usr/bin/env bash
# The main job on the built-in default: installs what is missing, builds, runs `hairtool demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked
"${CARGO_TARGET_DIR:-target}/release/hairtool" demo --out "${1:-out/demo}"
