#!/usr/bin/env bash
# The inference benchmark of issue 5 (Table 2 and the ablations) on held-out synthetic cases:
#   scripts/bench-infer.sh RUN DATA COLLECTION OUT [CASES] [EXTRA INFER FLAGS...]
# RUN: a training run (final checkpoint); DATA: its synth dataset (manifest.json); COLLECTION:
# the strand files the dataset was made from (NAME.data); CASES: how many test hairstyles.
# Cases are spread over the test split (every len/CASES-th name). For each case: `hairtool case`
# (random similarity, front view), then `infer` full and with each ablation (--no-labels,
# --no-correct, --no-refine; same iteration budget), and the oracle field (--oracle-strands: the
# ground truth's field at the same nodes, the extraction's upper bound), then `compare` against
# the ground truth (image metrics in the input view; 3D: orientation error, the truth's points
# within 5 mm of a reconstructed strand and the reverse, strand-length median and p90 against the
# truth's). OUT/report.md has the table per case and overall, with the pictures (four views of
# every reconstruction and of the truth).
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
  [ -f "$OUT/$n/truth_views.png" ] || "$HAIRTOOL" render "$c/truth.data" -o "$OUT/$n/truth_views.png" --size 256 > /dev/null
  for v in full no-labels no-correct no-refine oracle; do
    o="$OUT/$n/$v"
    flags=()
    case "$v" in full) ;; oracle) flags=(--oracle-strands "$c/truth.data") ;; *) flags=("--$v") ;; esac
    if [ ! -f "$o/report.json" ]; then
      "$HAIRTOOL" infer --mesh "$c/lrm.obj" --strand-map "$c/strand_map.png" --mask "$c/mask.png" \
        --camera "$c/camera.json" --checkpoint "$RUN" --out "$o" --quiet "${flags[@]}" "$@" > "$o.log" 2>&1 || { echo "infer failed: $o.log"; continue; }
    fi
    "$HAIRTOOL" compare --strands "$o/strands.data" --truth "$c/truth.data" --strand-map "$c/strand_map.png" \
      --mask "$c/mask.png" --camera "$c/camera_bust.json" --json > "$o/compare.json"
  done
done
python3 - "$OUT" $names <<'PY'
import json, sys, os, math, statistics as st
out, names = sys.argv[1], sys.argv[2:]
variants = ["full", "no-labels", "no-correct", "no-refine", "oracle"]
keys = ["iou", "ori", "ori3d", "tnear", "rnear", "len", "tlen", "p90", "tp90", "rot", "scale", "sec"]
def row(n, v):
    d = os.path.join(out, n, v)
    try:
        r = json.load(open(os.path.join(d, "report.json"))); c = json.load(open(os.path.join(d, "compare.json")))
        t = json.load(open(os.path.join(out, n, "case", "truth.json")))
    except Exception:
        return None
    a, s3 = r["image_agreement"], c["strands_3d"] or {}
    x = {"iou": a["iou"], "ori": a["orientation_error_deg"], "ori3d": s3.get("mean_deg"),
         "tnear": 100 * s3.get("truth_points_near", 0), "rnear": 100 * s3.get("reconstructed_points_near", 0),
         "sec": r["total_seconds"]}
    rl, tl = s3.get("reconstructed_length_mm") or {}, s3.get("truth_length_mm") or {}
    x.update({"len": rl.get("median"), "p90": rl.get("p90"), "tlen": tl.get("median"), "tp90": tl.get("p90")})
    f, w = r["transform"], t["bust_from_lrm"]
    dot = min(1.0, abs(sum(p * q for p, q in zip(f["rotation_wxyz"], w["rotation_wxyz"]))))
    x["rot"], x["scale"] = 2 * math.degrees(math.acos(dot)), 100 * abs(f["scale"] / w["scale"] - 1)
    return x
fmt = lambda v, d=3: "–" if v is None else f"{v:.{d}f}"
head = ("| variant | IoU | Ori-Err (°) | 3D ori err (°) | truth ≤ 5 mm (%) | ours ≤ 5 mm (%) | median length (mm) | truth median | p90 length | truth p90 | fit rot err (°) | fit scale err (%) | seconds |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
def line(v, x):
    return (f"| {v} | {fmt(x['iou'])} | {fmt(x['ori'], 1)} | {fmt(x['ori3d'], 1)} | {fmt(x['tnear'], 1)} | {fmt(x['rnear'], 1)} | "
            f"{fmt(x['len'], 0)} | {fmt(x['tlen'], 0)} | {fmt(x['p90'], 0)} | {fmt(x['tp90'], 0)} | {fmt(x['rot'], 2)} | {fmt(x['scale'], 2)} | {fmt(x['sec'], 1)} |")
rows = {n: {v: row(n, v) for v in variants} for n in names}
mean = {}
for v in variants:
    xs = [rows[n][v] for n in names if rows[n][v]]
    mean[v] = {k: (st.mean([x[k] for x in xs if x[k] is not None]) if any(x[k] is not None for x in xs) else None) for k in keys}
summary = [f"cases: {len(names)}", "", head] + [line(v, mean[v]) for v in variants]
print("\n".join(summary))
md = ["# Inference benchmark", "", "Means over the cases:", ""] + summary[2:]
for n in names:
    md += ["", f"## {n}", "", head] + [line(v, rows[n][v]) for v in variants if rows[n][v]]
    md += ["", "The truth (front, side, back), then the full reconstruction and the oracle field's (front, left, back, right):", "",
           f"![truth]({n}/truth_views.png)", "", f"![full]({n}/full/preview_views.png)", "", f"![oracle]({n}/oracle/preview_views.png)"]
open(os.path.join(out, "report.md"), "w").write("\n".join(md) + "\n")
print(f"report: {os.path.join(out, 'report.md')}")
PY
