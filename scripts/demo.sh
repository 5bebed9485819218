#!/usr/bin/env bash
# The main job on the built-in default: installs what is missing, builds, runs `hairtool demo`
# (procedural collection → synth → train → eval → infer → report.md / report.html).
#   ./scripts/demo.sh [OUT] [demo flags, e.g. --minutes 10 --cases 3]
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked
out="${1:-out/demo}"
shift || true
"${CARGO_TARGET_DIR:-target}/release/hairtool" demo --out "$out" "$@"
