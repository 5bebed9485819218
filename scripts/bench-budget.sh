#!/usr/bin/env bash
# Does the storage budget cost accuracy? The learning benchmark's setting (scripts/bench-train.sh:
# the same procedural collection, configs/synth-small.toml, configs/train-bench.toml, seeds and
# time budget) trained twice side by side, one thread each: on full tuples (uniform_max_rows = 0)
# and on tuples at the default budget (uniform_max_rows = 500 000); Table 1 on the test split of
# each, and the difference of the mean angular errors. Not a CI test.
#   scripts/bench-budget.sh [OUT=../bench-budget] [MINUTES=58] [COUNT=336] [MAX_ROWS=500000]
# Every stage skips what is already there (an interrupted training resumes).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=${1:-../bench-budget}
MINUTES=${2:-58}
COUNT=${3:-336}
MAX_ROWS=${4:-500000}
H=${CARGO_TARGET_DIR:-target}/release/hairtool
[ -x "$H" ] || cargo build --release --locked
H=$(cd "$(dirname "$H")" && pwd)/$(basename "$H")
mkdir -p "$OUT" && cd "$OUT"

[ -d collection ] || "$H" collection --count "$COUNT" --strands 2000 --out collection >/dev/null
{ cat "$ROOT/configs/synth-small.toml"; echo "uniform_max_rows = 0"; } > synth-full.toml
{ cat "$ROOT/configs/synth-small.toml"; echo "uniform_max_rows = $MAX_ROWS"; } > synth-budget.toml
"$H" synth collection --config synth-full.toml --out full >/dev/null
"$H" synth collection --config synth-budget.toml --out budget >/dev/null

train() { # DATA
  local resume=()
  [ -e "runs/$1/latest" ] && resume=(--resume)
  RAYON_NUM_THREADS=${THREADS:-1} "$H" train --data "$1" --config "$ROOT/configs/train-bench.toml" --out "runs/$1" \
    --minutes "$MINUTES" --quiet "${resume[@]}" > "train-$1.log" 2>&1
}
if [ ! -e runs/full/done ] || [ ! -e runs/budget/done ]; then
  train full & a=$!
  train budget & b=$!
  wait $a && touch runs/full/done
  wait $b && touch runs/budget/done
fi
for d in full budget; do
  [ -e "evals/$d/eval-test.json" ] || "$H" eval --checkpoint "runs/$d" --data "$d" --split test --out "evals/$d" >/dev/null &
done
wait

python3 - "$MAX_ROWS" <<'PY'
import json, sys, glob
def rows(d):
    m = json.load(open(f"{d}/manifest.json"))
    return [e["counts"]["uniform"] for e in m["entries"]]
full, budget = rows("full"), rows("budget")
capped = sum(1 for f, b in zip(full, budget) if b < f)
print(f"tuples: {len(full)}; uniform rows full {min(full)}-{max(full)} (median {sorted(full)[len(full)//2]}), "
      f"budget {min(budget)}-{max(budget)}; {capped} of {len(full)} capped at {sys.argv[1]}")
r = {}
for d in ("full", "budget"):
    e = json.load(open(f"evals/{d}/eval-test.json"))
    it = json.load(open(glob.glob(f"runs/{d}/ckpt-*/state.json")[-1]))["iteration"]
    r[d] = e["total"]["mean_angle_deg"]["mean"]
    print(f"{d:6s}: {it} iterations; test mean angular error {r[d]:.2f} deg (curly {e['curly']['mean_angle_deg']['mean']:.2f}, "
          f"straight {e['straight']['mean_angle_deg']['mean']:.2f}; {e['total']['hairstyles']} hairstyles)")
print(f"budget - full: {r['budget'] - r['full']:+.2f} deg (goal: at most 1 deg in magnitude)")
PY
