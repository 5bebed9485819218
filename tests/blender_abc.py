"""Checks hairtool's Alembic groom with Blender's own importer (bpy, in the venv that
scripts/blender-venv.sh makes).

    python blender_abc.py GROOM.abc SOURCE.data [--samples N]
        Imports GROOM.abc with bpy.ops.wm.alembic_import (scale 0.01: the file is in
        centimetres) and compares the curve count, point count and N positions, in Blender's
        world frame (metres, z up), with the strands of SOURCE.data read here independently
        (USC .data: int32 strand count, then per strand an int32 point count and float32 xyz);
        strands of fewer than 2 points are not in the groom. hairtool's frame is y up, so a
        source point (x, y, z) is expected at (x, -z, y). Exits 1 on a mismatch.

    python blender_abc.py --export-reference OUT.abc
        Writes a reference file with Blender's own exporter (bpy.ops.wm.alembic_export) from
        a Curves object of two curves (3 and 4 points); crates/strands/tests/alembic.rs reads it.

Prints one JSON line with what Blender read and the seconds it took.
"""

import json
import struct
import sys
import time


def read_usc(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack_from("<i", data, 0)
    pos, strands = 4, []
    for _ in range(n):
        (k,) = struct.unpack_from("<i", data, pos)
        pos += 4
        xyz = struct.unpack_from("<%df" % (3 * k), data, pos)
        pos += 12 * k
        strands.append([xyz[3 * i : 3 * i + 3] for i in range(k)])
    if pos != len(data):
        raise SystemExit("%s: %d trailing bytes" % (path, len(data) - pos))
    return strands


def imported_curves(bpy):
    """(curve point counts, world positions) of every curves object in the scene."""
    counts, points = [], []
    for obj in bpy.context.scene.objects:
        m = obj.matrix_world
        if obj.type == "CURVES":
            data = obj.data
            pos = data.attributes["position"].data
            for c in data.curves:
                counts.append(c.points_length)
                for i in range(c.first_point_index, c.first_point_index + c.points_length):
                    points.append(tuple(m @ pos[i].vector))
        elif obj.type == "CURVE":
            for spline in obj.data.splines:
                pts = spline.points if len(spline.points) else spline.bezier_points
                counts.append(len(pts))
                for p in pts:
                    co = p.co
                    points.append(tuple(m @ co.to_3d()))
    return counts, points


def check(abc, source, samples):
    import bpy

    strands = [s for s in read_usc(source) if len(s) >= 2]
    expected = [(x, -z, y) for s in strands for (x, y, z) in s]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.time()
    result = bpy.ops.wm.alembic_import(filepath=abc, scale=0.01, as_background_job=False)
    seconds = time.time() - t0
    counts, points = imported_curves(bpy)
    report = {
        "import_result": sorted(result),
        "objects": [(o.name, o.type) for o in bpy.context.scene.objects],
        "curves": len(counts),
        "points": len(points),
        "expected_curves": len(strands),
        "expected_points": len(expected),
        "import_seconds": round(seconds, 3),
    }
    failures = []
    if counts != [len(s) for s in strands]:
        failures.append("curve point counts differ (first %s vs %s)" % (counts[:5], [len(s) for s in strands][:5]))
    worst = 0.0
    if len(points) == len(expected) and points:
        step = max(1, len(points) // max(1, samples))
        picked = sorted(set(list(range(0, len(points), step)) + [len(points) - 1]))
        for i in picked:
            d = max(abs(a - b) for a, b in zip(points[i], expected[i]))
            worst = max(worst, d)
        report["positions_checked"] = len(picked)
        report["first_point"] = [round(v, 6) for v in points[0]]
        report["last_point"] = [round(v, 6) for v in points[-1]]
        # f32 centimetres scaled by 0.01 in Blender: a few f32 steps at head size.
        if worst > 1e-6:
            failures.append("positions differ by up to %.3g m" % worst)
    else:
        failures.append("point count %d, expected %d" % (len(points), len(expected)))
    report["max_position_error_m"] = worst
    report["failures"] = failures
    print(json.dumps(report))
    return 1 if failures else 0


def export_reference(out):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    curves = bpy.data.hair_curves.new("RefHair")
    curves.add_curves([3, 4])
    pts = [(0, 0, 0), (0, 0.1, 0), (0, 0.2, 0.01), (0.1, 0, 0), (0.1, 0.1, 0), (0.1, 0.2, 0), (0.12, 0.3, 0.02)]
    for p, co in zip(curves.points, pts):
        p.position = co
        p.radius = 0.005
    obj = bpy.data.objects.new("RefHair", curves)
    bpy.context.scene.collection.objects.link(obj)
    t0 = time.time()
    bpy.ops.wm.alembic_export(filepath=out, start=1, end=1, export_hair=True)
    print(json.dumps({"exported": out, "export_seconds": round(time.time() - t0, 3), "blender": bpy.app.version_string}))
    return 0


def main(argv):
    if len(argv) == 2 and argv[0] == "--export-reference":
        return export_reference(argv[1])
    samples = 50
    if "--samples" in argv:
        i = argv.index("--samples")
        samples = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    return check(argv[0], argv[1], samples)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
