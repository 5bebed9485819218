#!/usr/bin/env bash
# Side-by-side benchmark of `hairtool synth` and the Python peer (../shared/peers/synth_peer.py)
# on one full-size hairstyle (default ../shared/bench/wavy_10k.data) with the USC bust, in one
# run on this machine: wall time, peak RSS, per-stage seconds and the speed-up. ROUNDS (default
# 3) pairs run one after the other; a shared machine's speed drifts, so the median ratio of the
# pairs is the figure to quote.
#   [ROUNDS=N] scripts/bench-synth.sh [STRANDS_FILE] [BUST]
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared}
IN=${1:-$SHARED/bench/wavy_10k.data}
BUST=${2:-$SHARED/fixtures/usc/head_model.obj}
ROUNDS=${ROUNDS:-3}
PY=$(./scripts/checks-venv.sh)
H=${CARGO_TARGET_DIR:-target}/release/hairtool
cargo build --release --locked >/dev/null
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
mkdir -p "$T/in"; cp "$IN" "$T/in/"
for r in $(seq "$ROUNDS"); do
  rm -rf "$T/out"
  /usr/bin/time -f "%e %M" -o "$T/ht$r" "$H" synth "$T/in" --bust "$BUST" --out "$T/out" >/dev/null 2>&1
  cp "$(ls "$T"/out/timings/*.json | head -1)" "$T/stages$r.json"
  /usr/bin/time -f "%e %M" -o "$T/pt$r" "$PY" "$SHARED/peers/synth_peer.py" "$IN" "$BUST" "$T/peer.h5" > "$T/peer$r.json"
done
"$PY" - "$T" "$ROUNDS" <<'PY'
import sys, json, glob, statistics, h5py
t, rounds = sys.argv[1], int(sys.argv[2])
ratios = []
for r in range(1, rounds + 1):
    ht, hm = map(float, open(f"{t}/ht{r}").read().split())
    pt, pm = map(float, open(f"{t}/pt{r}").read().split())
    ours = json.loads(open(f"{t}/stages{r}.json").read())
    peer = json.loads(open(f"{t}/peer{r}.json").read().strip().splitlines()[-1])
    ratios.append(pt / ht)
    print(f"round {r}: hairtool {ht:.2f} s wall, {hm/1e6:.2f} GB peak; peer {pt:.2f} s, {pm/1e6:.2f} GB; speed-up {pt/ht:.1f}x")
    print(f"  hairtool stages {ours}")
    print(f"  peer stages     {peer['seconds']}")
h = h5py.File(glob.glob(f"{t}/out/tuples/*.h5")[0]); counts = json.loads(h.attrs["counts"])
print(f"counts:   uniform {counts['uniform']} vs {peer['uniform']}, salient {counts['salient']} vs {peer['salient']}, "
      f"queries {counts['queries']} vs {peer['queries']}, surface faces {counts['surface_faces']} vs {peer['surface_faces']}")
print(f"speed-up: {statistics.median(ratios):.1f}x median of {rounds} ({', '.join(f'{x:.1f}' for x in ratios)})")
PY
