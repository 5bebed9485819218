#!/usr/bin/env bash
# Side-by-side benchmark of `hairtool synth` and the Python peer (../shared/peers/synth_peer.py)
# with the USC bust, in one run on this machine: wall time, peak RSS, per-stage seconds and the
# speed-up, on
#   1. one full-size hairstyle (default ../shared/bench/wavy_10k.data), ROUNDS pairs (default 3);
#   2. a DiffLocks-size hairstyle (100 000 strands x 256 points), BIG_ROUNDS pairs (default 1;
#      BIG_ROUNDS=0 skips it): grown by `hairtool generate` into $CACHE once, written as a
#      DiffLocks .npz in DiffLocks' frame and read by synth with `--frame difflocks`; the peer
#      (which reads USC .data only) gets the same points converted into the USC frame.
# Pairs run one after the other; a shared machine's speed drifts, so the median ratio of the
# pairs is the figure to quote.
#   [ROUNDS=N] [BIG_ROUNDS=N] [CACHE=DIR] scripts/bench-synth.sh [STRANDS_FILE] [BUST]
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared}
IN=${1:-$SHARED/bench/wavy_10k.data}
BUST=${2:-$SHARED/fixtures/usc/head_model.obj}
ROUNDS=${ROUNDS:-3}
BIG_ROUNDS=${BIG_ROUNDS:-1}
CACHE=${CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/hairtool/bench}
PY=$(./scripts/checks-venv.sh)
H=${CARGO_TARGET_DIR:-target}/release/hairtool
cargo build --release --locked >/dev/null
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT

# The DiffLocks-size hairstyle, made once: the .npz (DiffLocks frame) for hairtool, the same
# points in the USC frame as .data for the peer.
BIG=$CACHE/difflocks_100k.npz
BIG_USC=$CACHE/difflocks_100k_usc.data
if [ "$BIG_ROUNDS" -gt 0 ] && { [ ! -f "$BIG" ] || [ ! -f "$BIG_USC" ]; }; then
  mkdir -p "$CACHE"
  "$H" generate --style wavy --strands 100000 --points-per-strand 256 --seed 0 --bust "$BUST" \
    --frame difflocks -o "$CACHE/.tmp.npz" >/dev/null
  "$H" convert "$CACHE/.tmp.npz" "$CACHE/.tmp.data" --frame difflocks >/dev/null
  mv "$CACHE/.tmp.data" "$BIG_USC"
  mv "$CACHE/.tmp.npz" "$BIG"
fi

# bench TAG ROUNDS HAIRTOOL_INPUT PEER_INPUT [SYNTH_FLAGS...]: ROUNDS pairs into $T/TAG.
bench() {
  local tag=$1 rounds=$2 in=$3 peer_in=$4; shift 4
  local d=$T/$tag
  mkdir -p "$d/in"; cp "$in" "$d/in/"
  for r in $(seq "$rounds"); do
    rm -rf "$d/out"
    /usr/bin/time -f "%e %M" -o "$d/ht$r" "$H" synth "$d/in" --bust "$BUST" --out "$d/out" "$@" >/dev/null 2>&1
    cp "$(ls "$d"/out/timings/*.json | head -1)" "$d/stages$r.json"
    /usr/bin/time -f "%e %M" -o "$d/pt$r" "$PY" "$SHARED/peers/synth_peer.py" "$peer_in" "$BUST" "$d/peer.h5" > "$d/peer$r.json"
  done
}

report() {
  "$PY" - "$T/$1" "$2" <<'PY'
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
}

bench wavy "$ROUNDS" "$IN" "$IN"
report wavy "$ROUNDS"
if [ "$BIG_ROUNDS" -gt 0 ]; then
  bench difflocks "$BIG_ROUNDS" "$BIG" "$BIG_USC" --frame difflocks
  echo "difflocks_100k (100 000 strands x 256 points, .npz in DiffLocks' frame, synth --frame difflocks; the peer on the same points as USC .data):"
  report difflocks "$BIG_ROUNDS"
fi
