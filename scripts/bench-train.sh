#!/usr/bin/env bash
# The learning benchmark of issue 4 (not a CI test): a procedural collection of mixed styles →
# synth (small tuples) → two tiny-model trainings side by side on this machine, with and
# without even sampling, each for at most MINUTES → Table 1 on the test split for both models
# and both baselines (mean-latent decoder, nearest training hairstyle) → summary.md.
#   scripts/bench-train.sh [OUT=../bench-train] [MINUTES=58] [COUNT=336]
# Every stage skips what is already there, so a rerun after a kill goes on (an interrupted
# training resumes from its last checkpoint, with its time budget restarted).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=${1:-../bench-train}
MINUTES=${2:-58}
COUNT=${3:-336}
H=${CARGO_TARGET_DIR:-target}/release/hairtool
[ -x "$H" ] || cargo build --release --locked
H=$(cd "$(dirname "$H")" && pwd)/$(basename "$H")
mkdir -p "$OUT" && cd "$OUT"

[ -d collection ] || "$H" collection --count "$COUNT" --strands 2000 --out collection
"$H" synth collection --config "$ROOT/configs/synth-small.toml" --out synth

# One thread each: the two runs share the machine's 2 cores.
train() { # RUN CONFIG
  local resume=()
  [ -e "runs/$1/latest" ] && resume=(--resume)
  RAYON_NUM_THREADS=${THREADS:-1} "$H" train --data synth --config "$2" --out "runs/$1" \
    --minutes "$MINUTES" --quiet "${resume[@]}" > "train-$1.log" 2>&1
}
if [ ! -e runs/even/done ] || [ ! -e runs/no-even/done ]; then
  train even "$ROOT/configs/train-bench.toml" & a=$!
  train no-even "$ROOT/configs/train-bench-no-even.toml" & b=$!
  wait $a && touch runs/even/done
  wait $b && touch runs/no-even/done
fi

ev() { # RUN PREDICTOR
  local f=evals/$1/eval-test.json
  [ "$2" = model ] || f=evals/$1/eval-test-$2.json
  [ -e "$f" ] || "$H" eval --checkpoint "runs/$1" --data synth --split test --predictor "$2" --out "evals/$1" > /dev/null
}
ev even model & ev no-even model & wait
ev even mean-latent & ev even nearest-training & wait

python3 - <<'PY'
import json
rows = [("model, even sampling", "evals/even/eval-test.json"),
        ("model, without even sampling", "evals/no-even/eval-test.json"),
        ("baseline: mean-latent decoder (even-sampling run)", "evals/even/eval-test-mean-latent.json"),
        ("baseline: nearest training hairstyle", "evals/even/eval-test-nearest-training.json")]
def cell(g, k):
    return f"{g[k]['mean']:.2f} ± {g[k]['std']:.2f}"
out = ["| test split (hairstyles: curly / straight / total) | curly MAE (°) | straight MAE (°) | total MAE (°) | total MSE | total median (°) |",
       "|---|---:|---:|---:|---:|---:|"]
for name, path in rows:
    d = json.load(open(path))
    g = d
    n = "/".join(str(g[k]["hairstyles"]) for k in ("curly", "straight", "total"))
    out.append(f"| {name} ({n}) | {cell(g['curly'], 'mean_angle_deg')} | {cell(g['straight'], 'mean_angle_deg')} | "
               f"{cell(g['total'], 'mean_angle_deg')} | {cell(g['total'], 'mse')} | {cell(g['total'], 'median_angle_deg')} |")
open("summary.md", "w").write("\n".join(out) + "\n")
print("\n".join(out))
PY
