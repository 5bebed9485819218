#!/usr/bin/env bash
# The test command: installs what the tests need, runs the whole workspace's tests (release
# profile: the same build as `cargo build --release`, so nothing compiles twice), then the
# acceptance checks in ../shared/checks for the features that are done, which read hairtool's
# outputs with independent Python readers.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked
cargo test --release --locked --workspace
# Alembic grooms in Blender: its importer reads a groom hairtool wrote (tests/blender_abc.py
# compares counts and positions with the source), and hairtool's reader reads a file Blender's
# exporter wrote. bpy lives in a venv of its own (scripts/blender-venv.sh).
BPY=$(./scripts/blender-venv.sh)
ABC_DIR=$(mktemp -d)
"${CARGO_TARGET_DIR:-target}/release/hairtool" generate --style wavy --strands 200 --seed 1 -q -o "$ABC_DIR/wavy.data"
"${CARGO_TARGET_DIR:-target}/release/hairtool" convert "$ABC_DIR/wavy.data" "$ABC_DIR/wavy.abc"
"$BPY" tests/blender_abc.py "$ABC_DIR/wavy.abc" "$ABC_DIR/wavy.data"
"$BPY" tests/blender_abc.py --export-reference "$ABC_DIR/blender.abc"
HAIRTOOL_BLENDER_ABC="$ABC_DIR/blender.abc" cargo test --release --locked --workspace --test alembic reads_blender
rm -rf "$ABC_DIR"
# PyTorch interop (docs/pytorch.md): the safetensors export read by Python's safetensors
# package, and scripts/torch_dataset.py's draws against those of `hairtool train` (numpy and
# h5py only; the torch parts report themselves skipped). The cargo test above builds the
# torch_interop example they compare against.
INTEROP="${CARGO_TARGET_DIR:-target}/release/examples/torch_interop"
[ -x "$INTEROP" ] || { echo "missing $INTEROP (built by cargo test --workspace)" >&2; exit 1; }
PY=$(./scripts/checks-venv.sh)
"$PY" tests/safetensors_check.py --hairtool "${CARGO_TARGET_DIR:-target}/release/hairtool" --interop "$INTEROP"
"$PY" tests/torch_dataset_test.py --interop "$INTEROP"
SHARED=${SHARED:-../shared}
if [ -d "$SHARED/checks" ]; then
  PY=$(./scripts/checks-venv.sh)
  fails=0; total=0
  for c in ${CHECKS:-02-formats 02-badinput 02-generate 03-synth 07-read-per-sample 11-conventions}; do
    total=$((total+1))
    echo "== acceptance check $c"
    if HAIRTOOL="${CARGO_TARGET_DIR:-target}/release/hairtool" PYTHON="$PY" SHARED="$SHARED" bash "$SHARED/checks/$c.sh"; then :; else fails=$((fails+1)); echo "!! $c failed"; fi
  done
  echo "acceptance: $((total-fails)) passed, $fails failed"
  [ "$fails" -eq 0 ]
elif [ "${CI:-}" = "true" ]; then
  echo "CI=true but $SHARED/checks is missing" >&2; exit 1
else
  echo "note: $SHARED/checks not found, acceptance checks skipped"
fi
