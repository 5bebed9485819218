#!/usr/bin/env bash
# The inference benchmark of issue 5 (Table 2 and the ablations) on held-out synthetic cases:
#   scripts/bench-infer.sh RUN DATA COLLECTION OUT [CASES] [EXTRA INFER FLAGS...]
# RUN: a training run (final checkpoint); DATA: its synth dataset (manifest.json); COLLECTION:
# the strand files the dataset was made from (NAME.data); CASES: how many test hairstyles.
# Cases are spread over the test split (every len/CASES-th name). For each case: `hairtool case` (random similarity, front view), then `infer` full and with each
# ablation (--no-labels, --no-correct, --no-refine; same iteration budget), then `compare`
# against the ground truth (image metrics in the input view, 3D orientation error).
set -euo pipefail
HAIRTOOL="${HAIRTOOL:-${CARGO_TARGET_DIR:-target}/release/hairtool}"
RUN="$1"; DATA="$2"; COLL="$3"; OUT="$4"; CASES="${5:-4}"; shift 5 || shift $#
mkdir -p "$OUT"
names=$(python3 -c "
import json,sys
m=json.load(open('$DATA/manifest.json'))
t=[e['name'] for e in m['entries'] if e['split']=='test']
k=max(1,len(t)//$CASES)
print(' '.join(t[::k][:$CASES]))")
for n in $names; do
  c="$OUT/$n/case"
  [ -f "$c/truth.json" ] || "$HAIRTOOL" case --strands "$COLL/$n.data" --tuple "$DATA/tuples/$n.h5" --out "$c" --seed 1
  for v in full no-labels no-correct no-refine; do
    o="$OUT/$n/$v"
    flag=""; [ "$v" != full ] && flag="--$v"
    if [ ! -f "$o/report.json" ]; then
      "$HAIRTOOL" infer --mesh "$c/lrm.obj" --strand-map "$c/strand_map.png" --mask "$c/mask.png" \
        --camera "$c/camera.json" --checkpoint "$RUN" --out "$o" --quiet $flag "$@" > "$o.log" 2>&1 || { echo "infer failed: $o.log"; continue; }
    fi
    "$HAIRTOOL" compare --strands "$o/strands.data" --truth "$c/truth.data" --strand-map "$c/strand_map.png" \
      --mask "$c/mask.png" --camera "$c/camera_bust.json" --json > "$o/compare.json"
  done
done
python3 - "$OUT" $names <<'PY'
import json, sys, os, statistics as st
out, names = sys.argv[1], sys.argv[2:]
rows = {}
for v in ["full", "no-labels", "no-correct", "no-refine"]:
    vals = {"iou": [], "ori": [], "ori3d": [], "cov": [], "sec": [], "rot": [], "scale": []}
    for n in names:
        d = os.path.join(out, n, v)
        try:
            r = json.load(open(os.path.join(d, "report.json"))); c = json.load(open(os.path.join(d, "compare.json")))
            t = json.load(open(os.path.join(out, n, "case", "truth.json")))
        except Exception:
            continue
        a = r["image_agreement"]
        vals["iou"].append(a["iou"])
        if a["orientation_error_deg"] is not None: vals["ori"].append(a["orientation_error_deg"])
        s3 = c["strands_3d"]
        if s3 and s3["mean_deg"] is not None: vals["ori3d"].append(s3["mean_deg"]); vals["cov"].append(s3["covered_fraction"])
        vals["sec"].append(r["total_seconds"])
        f, w = r["transform"], t["bust_from_lrm"]
        q1, q2 = f["rotation_wxyz"], w["rotation_wxyz"]
        import math
        dot = min(1.0, abs(sum(a*b for a, b in zip(q1, q2))))
        vals["rot"].append(2 * math.degrees(math.acos(dot))); vals["scale"].append(100 * abs(f["scale"] / w["scale"] - 1))
    rows[v] = vals
m = lambda xs: f"{st.mean(xs):.3f}" if xs else "–"
print(f"cases: {len(names)}")
print("| variant | IoU | Ori-Err (°) | 3D ori err (°) | GT covered | fit rot err (°) | fit scale err (%) | seconds |")
print("|---|---:|---:|---:|---:|---:|---:|---:|")
for v, x in rows.items():
    print(f"| {v} | {m(x['iou'])} | {m(x['ori'])} | {m(x['ori3d'])} | {m(x['cov'])} | {m(x['rot'])} | {m(x['scale'])} | {m(x['sec'])} |")
PY
