#!/usr/bin/env bash
# Side-by-side benchmark of `hairtool synth` and the Python peer (../shared/peers/synth_peer.py)
# on one full-size hairstyle (default ../shared/bench/wavy_10k.data) with the USC bust, in one
# run on this machine: wall time, peak RSS, per-stage seconds and the speed-up.
#   scripts/bench-synth.sh [STRANDS_FILE] [BUST]
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared}
IN=${1:-$SHARED/bench/wavy_10k.data}
BUST=${2:-$SHARED/fixtures/usc/head_model.obj}
PY=$(./scripts/checks-venv.sh)
H=${CARGO_TARGET_DIR:-target}/release/hairtool
cargo build --release --locked >/dev/null
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
mkdir -p "$T/in"; cp "$IN" "$T/in/"
/usr/bin/time -f "%e %M" -o "$T/ht" "$H" synth "$T/in" --bust "$BUST" --out "$T/out" >/dev/null 2>&1
/usr/bin/time -f "%e %M" -o "$T/pt" "$PY" "$SHARED/peers/synth_peer.py" "$IN" "$BUST" "$T/peer.h5" > "$T/peer.json"
"$PY" - "$T" <<'PY'
import sys, json, glob, h5py
t = sys.argv[1]
ht, hm = map(float, open(f"{t}/ht").read().split())
pt, pm = map(float, open(f"{t}/pt").read().split())
h = h5py.File(glob.glob(f"{t}/out/tuples/*.h5")[0])
ours = json.loads(open(glob.glob(f"{t}/out/timings/*.json")[0]).read()); counts = json.loads(h.attrs["counts"])
peer = json.loads(open(f"{t}/peer.json").read().strip().splitlines()[-1])
print(f"hairtool: {ht:.2f} s wall, {hm/1e6:.2f} GB peak; stages {ours}")
print(f"peer:     {pt:.2f} s wall, {pm/1e6:.2f} GB peak; stages {peer['seconds']}")
print(f"counts:   uniform {counts['uniform']} vs {peer['uniform']}, salient {counts['salient']} vs {peer['salient']}, "
      f"queries {counts['queries']} vs {peer['queries']}, surface faces {counts['surface_faces']} vs {peer['surface_faces']}")
print(f"speed-up: {pt/ht:.1f}x")
PY
