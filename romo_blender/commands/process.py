"""``process IN.c3d... -o OUTDIR``: the whole job on takes, without opening Blender.

Today: read and check each take, write it back as C3D and a JSON report, and
with ``--blend`` build the Blender scene (markers as animated empties) and save
it. Labelling and solving join here as they land.
"""

import json
import os
import sys
import time

from ..c3d_io import read_c3d, take_name, write_c3d
from ..errors import RomoError

HELP = "run the pipeline on C3D takes: writes C3D, a JSON report and optionally a .blend"


def add_arguments(p):
    p.add_argument("inputs", nargs="+", metavar="IN.c3d")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the results")
    p.add_argument("--blend", action="store_true", help="also build and save a .blend per take (needs bpy)")


def take_report(capture, seconds) -> dict:
    return {
        "take": capture.name,
        "frames": capture.n_frames,
        "frame_rate": capture.frame_rate,
        "points": capture.n_points,
        "missing_percent": round(100 * capture.missing_fraction(), 3),
        "read_s": round(seconds, 4),
    }


def save_blend(c3d_path, blend_path) -> dict:
    from ..blender_session import empty_scene, enable_source_tree, import_bpy

    bpy = import_bpy()
    if not hasattr(bpy.types, "ROMO_OT_import_c3d"):
        enable_source_tree()
    empty_scene()
    t = time.perf_counter()
    if bpy.ops.romo.import_c3d(filepath=c3d_path) != {"FINISHED"}:
        raise RomoError("Blender import failed", c3d_path)
    seconds = time.perf_counter() - t
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(blend_path))
    return {"blend": blend_path, "blender_import_s": round(seconds, 4),
            "empties": len(bpy.data.objects)}


def process_one(path, outdir, blend) -> dict:
    t = time.perf_counter()
    capture = read_c3d(path)
    report = take_report(capture, time.perf_counter() - t)
    out_c3d = os.path.join(outdir, f"{take_name(path)}.c3d")
    if os.path.abspath(out_c3d) == os.path.abspath(path):
        raise RomoError("output would overwrite the input; choose another -o folder", path)
    write_c3d(capture, out_c3d)
    report["c3d"] = out_c3d
    if blend:
        report.update(save_blend(path, os.path.join(outdir, f"{take_name(path)}.blend")))
    with open(os.path.join(outdir, f"{take_name(path)}.report.json"), "w") as fh:
        json.dump(report, fh, indent=2)
    return report


def run(args) -> int:
    try:
        os.makedirs(args.output, exist_ok=True)
    except OSError as exc:
        raise RomoError(f"cannot create output folder ({exc.strerror})", args.output) from None
    failed = 0
    for path in args.inputs:
        try:
            report = process_one(path, args.output, args.blend)
        except RomoError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        print(json.dumps(report))
    return 2 if failed else 0
