#!/usr/bin/env bash
# The training loader at scale (a benchmark, not a test): a procedural collection of COUNT
# wavy_10k-size hairstyles (10 000 strands × 100 points) → synth at the default storage budget
# → the loader alone (crates/doae/examples/loader_bench.rs): samples per second and MB read per
# sample with a cold page cache (every tuple evicted with posix_fadvise(DONTNEED) before each
# pass), for window reads (the sampling layout, what `hairtool train` does) and, side by side, for reading
# each drawn hairstyle's whole training arrays as the first loader did (on full, unbudgeted
# tuples of the same hairstyles); then the data wait as a share of a tiny-model training step
# (`hairtool train`, cold cache, from metrics.jsonl). Every stage skips what is already there.
#   scripts/bench-data.sh [OUT=../bench-data] [COUNT=200] [WHOLE=16]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=${1:-../bench-data}
COUNT=${2:-200}
WHOLE=${3:-16}
cargo build --release --locked >/dev/null
cargo build --release --locked --workspace --examples >/dev/null
T=${CARGO_TARGET_DIR:-target}/release
H=$(cd "$T" && pwd)/hairtool
B=$(cd "$T" && pwd)/examples/loader_bench
mkdir -p "$OUT" && cd "$OUT"

[ -d collection ] || "$H" collection --count "$COUNT" --strands 10000 --points-per-strand 100 --out collection >/dev/null
"$H" synth collection --out budget >/dev/null
# The same hairstyles without a budget, for the whole-tuple reads.
mkdir -p whole-in
ls collection | head -n "$WHOLE" | while read -r f; do ln -sf "$PWD/collection/$f" "whole-in/$f"; done
printf 'uniform_max_rows = 0\n' > full.toml
"$H" synth whole-in --config full.toml --out whole >/dev/null

# The tiny configuration's draws, a batch of 32 (the paper's), no validation.
sed -e 's/^batch_size = .*/batch_size = 32/' "$ROOT/configs/train-tiny.toml" > loader.toml
sed -i "s#^model = .*#model = \"$ROOT/configs/model/doae-tiny.json\"#" loader.toml

echo "dataset: $(ls budget/tuples | wc -l) tuples, $(du -sh budget/tuples | cut -f1) on disk ($(du -b budget/tuples/*.h5 | awk '{s+=$1; n++} END {printf "%.1f", s/n/1e6}') MB each); full tuples $(du -b whole/tuples/*.h5 | awk '{s+=$1; n++} END {printf "%.1f", s/n/1e6}') MB each"
for threads in 1 2 4 8; do
  "$B" budget loader.toml --layout windows --iterations 40 --threads "$threads" --cold
done
"$B" whole loader.toml --layout whole --iterations 2 --threads 2 --cold

# The data wait of a training step: the tiny model, batch 4, 30 iterations from a cold cache.
sed -e 's/^iterations = .*/iterations = 30/' -e 's/^val_every = .*/val_every = 0/' \
    -e 's/^checkpoint_every = .*/checkpoint_every = 1000/' loader.toml | sed -e 's/^batch_size = .*/batch_size = 4/' > step.toml
rm -rf run
"$B" budget step.toml --layout windows --iterations 1 --threads 1 --cold >/dev/null
"$H" train --data budget --config step.toml --out run --quiet >/dev/null
python3 - run/metrics.jsonl <<'PY'
import json, sys
lines = [json.loads(l) for l in open(sys.argv[1]) if '"train"' in l]
wait = sum(l.get("data_wait_s", 0) for l in lines[1:]); step = sum(l["seconds"] for l in lines[1:])
print(f"training step (tiny model, batch 4, {len(lines)} iterations, cold cache): data wait {wait:.3f} s of {step:.1f} s "
      f"({100 * wait / step:.2f} %; first iteration {lines[0]['data_wait_s']:.3f} of {lines[0]['seconds']:.2f} s)")
PY
