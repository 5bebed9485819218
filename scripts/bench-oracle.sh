#!/usr/bin/env bash
# The extraction's upper bound (issue 18): procedural hairstyles of every style made into cases,
# each reconstructed from its oracle field (`infer --oracle-strands`: the ground truth's field at
# the same nodes; no model), then compared with the truth.
#   scripts/bench-oracle.sh OUT [PER_STYLE] [STRANDS] [EXTRA INFER FLAGS...]
# PER_STYLE hairstyles of each of the six styles (default 2), STRANDS strands each (default
# 10000); synthesis with configs/synth-small.toml, cases with `hairtool case --seed 1`. Prints,
# and writes to OUT/report.md with the pictures, per case: Table 2 (IoU, Ori-Err, input view,
# occluded by the bust), the 3D orientation error, the truth's points within 5 mm of ours and the
# reverse, strand-length median and p90 against the truth's, and whether the case meets the
# bound (IoU >= 0.90, Ori-Err <= 10 deg, truth within 5 mm >= 90 %, median length within 15 %),
# and the Ori-Err floor of the metric on that hairstyle: the truth's odd strands against the
# strand map of its even strands (two disjoint, correct halves).
# With RUN=CHECKPOINT (a training run, e.g. the learning benchmark's), every case also gets a
# "model" row: the same case reconstructed by that model (no oracle), the same figures and
# pictures, so that what the model loses against the oracle shows case by case.
set -euo pipefail
HAIRTOOL="${HAIRTOOL:-${CARGO_TARGET_DIR:-target}/release/hairtool}"
OUT="$1"; PER="${2:-2}"; STRANDS="${3:-10000}"; shift $(( $# < 3 ? $# : 3 ))
cd "$(dirname "$0")/.."
mkdir -p "$OUT"
count=$((6 * PER))
[ -f "$OUT/collection/.done" ] || { "$HAIRTOOL" collection --count "$count" --strands "$STRANDS" --seed 7 --out "$OUT/collection" > /dev/null && touch "$OUT/collection/.done"; }
[ -f "$OUT/synth/.done" ] || { "$HAIRTOOL" synth "$OUT/collection" --out "$OUT/synth" --config configs/synth-small.toml --jobs 2 > /dev/null && touch "$OUT/synth/.done"; }
names=$(cd "$OUT/collection" && ls *.data | sed 's/\.data$//')
for n in $names; do
  c="$OUT/$n/case"
  [ -f "$c/truth.json" ] || "$HAIRTOOL" case --strands "$OUT/collection/$n.data" --tuple "$OUT/synth/tuples/$n.h5" --out "$c" --seed 1 > /dev/null
  [ -f "$OUT/$n/truth_views.png" ] || "$HAIRTOOL" render "$c/truth.data" -o "$OUT/$n/truth_views.png" --size 256 > /dev/null
  # The metric's floor: the truth's odd strands against the strand map of its even ones (two
  # disjoint halves of one hairstyle, both correct), same camera and line width.
  h="$OUT/$n/halves"
  if [ ! -f "$h/floor.json" ]; then
    mkdir -p "$h"
    python3 - "$c/truth.data" "$h" <<'PY'
import struct, sys
data = open(sys.argv[1], "rb").read()
(count,), at, strands = struct.unpack_from("<i", data, 0), 4, []
for _ in range(count):
    (k,) = struct.unpack_from("<i", data, at)
    strands.append(data[at:at + 4 + 12 * k]); at += 4 + 12 * k
for name, part in (("even", strands[0::2]), ("odd", strands[1::2])):
    open(f"{sys.argv[2]}/{name}.data", "wb").write(struct.pack("<i", len(part)) + b"".join(part))
PY
    "$HAIRTOOL" compare --strands "$h/even.data" --strand-map "$c/strand_map.png" --mask "$c/mask.png" \
      --camera "$c/camera_bust.json" --rendered-map "$h/even_map.png" --json > /dev/null
    "$HAIRTOOL" compare --strands "$h/odd.data" --strand-map "$h/even_map.png" --camera "$c/camera_bust.json" \
      --json > "$h/floor.json"
  fi
  for v in oracle ${RUN:+model}; do
    o="$OUT/$n/$v"
    if [ "$v" = oracle ]; then field=(--oracle-strands "$c/truth.data"); else field=(--checkpoint "$RUN"); fi
    if [ ! -f "$o/report.json" ]; then
      "$HAIRTOOL" infer --mesh "$c/lrm.obj" --strand-map "$c/strand_map.png" --mask "$c/mask.png" --camera "$c/camera.json" \
        "${field[@]}" --out "$o" --quiet "$@" > "$o.log" 2>&1 || { echo "infer failed: $o.log"; continue; }
    fi
    # Compared again only when the strands are newer than the comparison (a rerun over OUT
    # otherwise repeats every 3D comparison, ~20 s a case).
    if [ ! "$o/compare.json" -nt "$o/strands.data" ]; then
      "$HAIRTOOL" compare --strands "$o/strands.data" --truth "$c/truth.data" --strand-map "$c/strand_map.png" \
        --mask "$c/mask.png" --camera "$c/camera_bust.json" --json > "$o/compare.json.tmp"
      mv "$o/compare.json.tmp" "$o/compare.json"
    fi
  done
done
python3 - "$OUT" "oracle${RUN:+ model}" $names <<'PY'
import json, sys, os
out, variants, names = sys.argv[1], sys.argv[2].split(), sys.argv[3:]
head = ("| case | field | IoU | Ori-Err (°) | truth halves' Ori-Err (°) | 3D ori err (°) | truth ≤ 5 mm (%) | ours ≤ 5 mm (%) | median length (mm) | truth median | p90 | truth p90 | strands | bound |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
lines, met = [head], {v: 0 for v in variants}
for n in names:
    try:
        floor = json.load(open(os.path.join(out, n, "halves", "floor.json")))["image"]["orientation_error_deg"]
    except Exception:
        floor = None
    for v in variants:
        d = os.path.join(out, n, v)
        try:
            a = json.load(open(os.path.join(d, "report.json")))["image_agreement"]
            s = json.load(open(os.path.join(d, "compare.json")))["strands_3d"]
        except Exception:
            lines.append(f"| {n} | {v} | failed |"); continue
        rl, tl = s["reconstructed_length_mm"] or {}, s["truth_length_mm"] or {}
        ori = a["orientation_error_deg"]
        ok = (a["iou"] >= 0.9 and ori is not None and ori <= 10 and s["truth_points_near"] >= 0.9
              and rl and tl and abs(rl["median"] / tl["median"] - 1) <= 0.15)
        met[v] += ok
        f = lambda x, k=1: "–" if x is None else f"{x:.{k}f}"
        lines.append(f"| {n} | {v} | {a['iou']:.3f} | {f(ori)} | {f(floor)} | {f(s['mean_deg'])} | {100*s['truth_points_near']:.1f} | {100*s['reconstructed_points_near']:.1f} | "
                     f"{f(rl.get('median'),0)} | {f(tl.get('median'),0)} | {f(rl.get('p90'),0)} | {f(tl.get('p90'),0)} | {rl.get('strands', 0)} | {'met' if ok else 'not met'} |")
lines.append("")
lines += [f"{met[v]} of {len(names)} cases meet the bound with the {v} field." for v in variants]
print("\n".join(lines))
md = ["# The extraction's upper bound (oracle field)", ""] + lines
for n in names:
    md += ["", f"## {n}", "", "The truth (front, side, back), then the reconstruction from its oracle field (front, left, back, right):", "",
           f"![truth]({n}/truth_views.png)", "", f"![oracle]({n}/oracle/preview_views.png)"]
    if "model" in variants:
        md += ["", "The reconstruction by the model:", "", f"![model]({n}/model/preview_views.png)"]
open(os.path.join(out, "report.md"), "w").write("\n".join(md) + "\n")
print(f"report: {os.path.join(out, 'report.md')}")
PY
